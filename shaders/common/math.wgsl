// Numeric helpers shared by the projection and intersection passes.

// WGSL lets implementations assume floats are finite, so x != x may be folded away: test the bits.
fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn all_finite4(v: vec4<f32>) -> bool {
    return is_finite(v.x) && is_finite(v.y) && is_finite(v.z) && is_finite(v.w);
}

// The reference's tile rect: floor((p - r) / 16) .. floor((p + r + 15) / 16), clamped to the grid.
// Clamped in float before converting so that huge radii cannot overflow the integer conversion.
fn tile_rect(xy: vec2<f32>, radius: f32, grid: vec2<u32>) -> vec4<u32> {
    let g = vec2<f32>(grid);
    let lo = clamp(floor((xy - vec2<f32>(radius)) / 16.0), vec2<f32>(0.0), g);
    let hi = clamp(floor((xy + vec2<f32>(radius + 15.0)) / 16.0), vec2<f32>(0.0), g);
    return vec4<u32>(vec2<u32>(lo), vec2<u32>(hi));
}

// Minimum of q(d) = a dx^2 + 2 b dx dy + c dy^2 over d = xy - pixel, pixel on one edge of a box.
fn edge_min(a: f32, b: f32, c: f32, dx: f32, dy_lo: f32, dy_hi: f32) -> f32 {
    // Along the edge dx is fixed; q is a parabola in dy with its vertex at -b dx / c.
    let dy = clamp(-b * dx / c, dy_lo, dy_hi);
    return a * dx * dx + 2.0 * b * dx * dy + c * dy * dy;
}

// Whether the Gaussian can reach alpha >= 1/255 at some pixel centre of the tile (clipped to the
// image). Dropping the tiles where it cannot leaves the image unchanged (the pixel loop would skip
// the Gaussian there) and removes most intersections of faint or elongated Gaussians. The test is
// conservative: it uses the continuous minimum of the exponent over the tile box, with a margin.
fn tile_hit(xy: vec2<f32>, conic: vec3<f32>, opacity: f32, tile: vec2<u32>, image: vec2<u32>) -> bool {
    let lo = vec2<f32>(tile * TILE_SIZE);
    let hi = vec2<f32>(min(tile * TILE_SIZE + vec2<u32>(TILE_SIZE - 1u), image - vec2<u32>(1u)));
    // d = xy - pixel ranges over [xy - hi, xy - lo].
    let dlo = xy - hi;
    let dhi = xy - lo;
    var q = 0.0;
    let inside = all(dlo <= vec2<f32>(0.0)) && all(dhi >= vec2<f32>(0.0));
    if (!inside) {
        let a = conic.x;
        let b = conic.y;  // -2 power = a dx^2 + 2 b dx dy + c dy^2
        let c = conic.z;
        let q1 = min(edge_min(a, b, c, dlo.x, dlo.y, dhi.y), edge_min(a, b, c, dhi.x, dlo.y, dhi.y));
        let q2 = min(edge_min(c, b, a, dlo.y, dlo.x, dhi.x), edge_min(c, b, a, dhi.y, dlo.x, dhi.x));
        q = min(q1, q2);
    }
    // alpha = opacity exp(-q / 2) >= 1/255  <=>  q <= 2 ln(255 opacity); keep a margin of 0.02.
    return 0.5 * q <= log(255.0 * opacity) + 0.02;
}
