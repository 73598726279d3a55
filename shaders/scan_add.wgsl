// Exclusive scan, step 3 of 3: scan each block locally and add its scanned block sum, in place.

override WORKGROUP: u32 = 64u;
override ITEMS: u32 = 16u;

@group(0) @binding(0) var<uniform> params: PassParams;             // length
@group(0) @binding(1) var<storage, read> block_sums: array<u32>;   // scanned block sums
@group(0) @binding(2) var<storage, read_write> data: array<u32>;   // [length], scanned in place

var<workgroup> partial: array<u32, WORKGROUP>;

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let block = linear_workgroup(wid, nwg);
    let n = params.length;
    if (block * WORKGROUP * ITEMS >= n) {
        return;
    }
    let begin = block * WORKGROUP * ITEMS + lid * ITEMS;
    let stop = min(begin + ITEMS, n);
    var sum = 0u;
    for (var i = begin; i < stop; i++) {
        sum += data[i];
    }
    partial[lid] = sum;
    workgroupBarrier();
    if (lid == 0u) {
        var running = block_sums[block];
        for (var k = 0u; k < WORKGROUP; k++) {
            let v = partial[k];
            partial[k] = running;
            running += v;
        }
    }
    workgroupBarrier();
    var running = partial[lid];
    for (var i = begin; i < stop; i++) {
        let v = data[i];
        data[i] = running;
        running += v;
    }
}
