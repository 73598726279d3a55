// Exclusive scan, step 2 of 3: one workgroup scans the block sums in place and records the total.

override WORKGROUP: u32 = 64u;
override ITEMS: u32 = 16u;

@group(0) @binding(0) var<uniform> params: PassParams;                  // length, total_slot
@group(0) @binding(1) var<storage, read_write> block_sums: array<u32>;  // [ceil(length / block)]
@group(0) @binding(2) var<storage, read_write> counters: array<u32>;

var<workgroup> partial: array<u32, WORKGROUP>;

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(local_invocation_index) lid: u32) {
    let block = WORKGROUP * ITEMS;
    let num_blocks = (params.length + block - 1u) / block;
    // Each invocation owns a contiguous chunk; chunks stay far below the driver's loop limit
    // (65,535 iterations) for any buffer that fits a binding.
    let chunk = (num_blocks + WORKGROUP - 1u) / WORKGROUP;
    let begin = lid * chunk;
    let stop = min(begin + chunk, num_blocks);
    var sum = 0u;
    for (var i = begin; i < stop; i++) {
        sum += block_sums[i];
    }
    partial[lid] = sum;
    workgroupBarrier();
    if (lid == 0u) {
        var running = 0u;
        for (var k = 0u; k < WORKGROUP; k++) {
            let v = partial[k];
            partial[k] = running;
            running += v;
        }
        if (params.total_slot != NO_SLOT) {
            counters[params.total_slot] = running;
        }
    }
    workgroupBarrier();
    var running = partial[lid];
    for (var i = begin; i < stop; i++) {
        let v = block_sums[i];
        block_sums[i] = running;
        running += v;
    }
}
