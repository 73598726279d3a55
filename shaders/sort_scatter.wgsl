// Radix sort pass, step 2: move each key (and value) to its stable position. Each invocation owns
// ITEMS consecutive keys, so the rank of a key is: the scanned histogram entry of its (digit,
// block), plus the keys of that digit owned by earlier invocations, plus those before it in its
// own chunk. No atomics decide an order, so equal digits keep their input order.

override WORKGROUP: u32 = 64u;
override ITEMS: u32 = 16u;
override WITH_VALUES: bool = true;

@group(0) @binding(0) var<uniform> params: PassParams;        // length, count_slot, shift, num_blocks
@group(0) @binding(1) var<storage, read> counters: array<u32>;
@group(0) @binding(2) var<storage, read> keys_in: array<u32>;      // [length]
@group(0) @binding(3) var<storage, read> values_in: array<u32>;    // [length] when WITH_VALUES
@group(0) @binding(4) var<storage, read> histogram: array<u32>;    // scanned, [16 * num_blocks]
@group(0) @binding(5) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(6) var<storage, read_write> values_out: array<u32>;

var<workgroup> lo_counts: array<vec4<u32>, WORKGROUP>;
var<workgroup> hi_counts: array<vec4<u32>, WORKGROUP>;
var<workgroup> digit_base: array<u32, RADIX_DIGITS>;

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let block = linear_workgroup(wid, nwg);
    var n = params.length;
    if (params.count_slot != NO_SLOT) {
        n = min(n, counters[params.count_slot]);
    }
    if (block >= params.num_blocks || block * WORKGROUP * ITEMS >= n) {
        return;
    }
    for (var d = lid; d < RADIX_DIGITS; d += WORKGROUP) {
        digit_base[d] = histogram[d * params.num_blocks + block];
    }
    let begin = block * WORKGROUP * ITEMS + lid * ITEMS;
    let stop = min(begin + ITEMS, n);
    var counts = DigitCounts(vec4<u32>(0u), vec4<u32>(0u));
    for (var i = begin; i < stop; i++) {
        counts = digit_add(counts, digit_one((keys_in[i] >> params.shift) & 15u));
    }
    lo_counts[lid] = counts.lo;
    hi_counts[lid] = counts.hi;
    workgroupBarrier();
    // Exclusive prefix over invocations, serially (cheaper than a barrier tree on a CPU driver).
    if (lid == 0u) {
        var running = DigitCounts(vec4<u32>(0u), vec4<u32>(0u));
        for (var k = 0u; k < WORKGROUP; k++) {
            let c = DigitCounts(lo_counts[k], hi_counts[k]);
            lo_counts[k] = running.lo;
            hi_counts[k] = running.hi;
            running = digit_add(running, c);
        }
    }
    workgroupBarrier();
    var before = DigitCounts(lo_counts[lid], hi_counts[lid]);
    for (var i = begin; i < stop; i++) {
        let key = keys_in[i];
        let d = (key >> params.shift) & 15u;
        let rank = digit_base[d] + digit_get(before, d);
        before = digit_add(before, digit_one(d));
        keys_out[rank] = key;
        if (WITH_VALUES) {
            values_out[rank] = values_in[i];
        }
    }
}
