// Packed per-digit counters for the 4-bit radix sort: 16 digits x 16 bits in eight u32 words
// (digit d in word d >> 1, half d & 1; words 0-3 in lo, 4-7 in hi). Counting with selects keeps
// the counters in registers instead of a dynamically indexed array.

const RADIX_DIGITS: u32 = 16u;

struct DigitCounts {
    lo: vec4<u32>,
    hi: vec4<u32>,
}

fn digit_one(d: u32) -> DigitCounts {
    let w = vec4<u32>(d >> 1u);
    let inc = vec4<u32>(1u << ((d & 1u) << 4u));
    let lanes = vec4<u32>(0u, 1u, 2u, 3u);
    let zero = vec4<u32>(0u);
    return DigitCounts(select(zero, inc, lanes == w), select(zero, inc, lanes + vec4<u32>(4u) == w));
}

fn digit_add(a: DigitCounts, b: DigitCounts) -> DigitCounts {
    return DigitCounts(a.lo + b.lo, a.hi + b.hi);
}

fn digit_get(c: DigitCounts, d: u32) -> u32 {
    let w = d >> 1u;
    let v = select(c.hi, c.lo, w < 4u);
    return (v[w & 3u] >> ((d & 1u) << 4u)) & 0xffffu;
}
