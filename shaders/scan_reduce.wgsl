// Exclusive scan, step 1 of 3: the sum of each block of WORKGROUP * ITEMS elements.

override WORKGROUP: u32 = 64u;
override ITEMS: u32 = 16u;

@group(0) @binding(0) var<uniform> params: PassParams;            // length
@group(0) @binding(1) var<storage, read> data: array<u32>;        // [length]
@group(0) @binding(2) var<storage, read_write> block_sums: array<u32>;  // [ceil(length / block)]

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
    // One invocation adds the partial sums: on a CPU driver a serial loop beats a tree of barriers.
    if (lid == 0u) {
        var total = 0u;
        for (var k = 0u; k < WORKGROUP; k++) {
            total += partial[k];
        }
        block_sums[block] = total;
    }
}
