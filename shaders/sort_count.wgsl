// Radix sort pass, step 1: per block, how many keys have each 4-bit digit. The histogram is
// digit-major ([16, num_blocks]) so that one exclusive scan of it gives every (digit, block) its
// first output position. Blocks beyond the live count write zeros.

override WORKGROUP: u32 = 64u;
override ITEMS: u32 = 16u;

@group(0) @binding(0) var<uniform> params: PassParams;        // length, count_slot, shift, num_blocks
@group(0) @binding(1) var<storage, read> counters: array<u32>;
@group(0) @binding(2) var<storage, read> keys: array<u32>;    // [length]
@group(0) @binding(3) var<storage, read_write> histogram: array<u32>;  // [16 * num_blocks]

var<workgroup> lo_counts: array<vec4<u32>, WORKGROUP>;
var<workgroup> hi_counts: array<vec4<u32>, WORKGROUP>;

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let block = linear_workgroup(wid, nwg);
    if (block >= params.num_blocks) {
        return;
    }
    var n = params.length;
    if (params.count_slot != NO_SLOT) {
        n = min(n, counters[params.count_slot]);
    }
    let begin = block * WORKGROUP * ITEMS + lid * ITEMS;
    let stop = min(begin + ITEMS, n);
    var counts = DigitCounts(vec4<u32>(0u), vec4<u32>(0u));
    for (var i = begin; i < stop; i++) {
        counts = digit_add(counts, digit_one((keys[i] >> params.shift) & 15u));
    }
    lo_counts[lid] = counts.lo;
    hi_counts[lid] = counts.hi;
    workgroupBarrier();
    for (var d = lid; d < RADIX_DIGITS; d += WORKGROUP) {
        var total = 0u;
        for (var k = 0u; k < WORKGROUP; k++) {
            total += digit_get(DigitCounts(lo_counts[k], hi_counts[k]), d);
        }
        histogram[d * params.num_blocks + block] = total;
    }
}
