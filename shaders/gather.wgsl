// Gather: the projected Gaussians in depth order, as the splat records the rasterizer reads from
// a texture, and each one's tile count ready for the intersection-offset scan.

override WORKGROUP: u32 = 64u;

@group(0) @binding(0) var<uniform> params: PassParams;                   // length = N
@group(0) @binding(1) var<storage, read> counters: array<u32>;
@group(0) @binding(2) var<storage, read> gaussian_from_sorted: array<u32>;  // [V]
@group(0) @binding(3) var<storage, read> projected: array<Projected>;   // [N]
@group(0) @binding(4) var<storage, read> tile_counts: array<u32>;       // [N]
@group(0) @binding(5) var<storage, read_write> splats: array<vec4<f32>>;  // [3 * N]
@group(0) @binding(6) var<storage, read_write> intersection_offsets: array<u32>;  // [N], counts here

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let s = linear_workgroup(wid, nwg) * WORKGROUP + lid;
    if (s >= params.length) {
        return;
    }
    if (s >= counters[SLOT_NUM_VISIBLE]) {
        intersection_offsets[s] = 0u;  // the scan runs over all N entries
        return;
    }
    let g = gaussian_from_sorted[s];
    let p = projected[g];
    // Splat texels: (x, y, opacity, 0), (conic a, b, c, radius), (r, g, b, 0).
    splats[3u * s] = vec4<f32>(p.xy_depth_opacity.xy, p.xy_depth_opacity.w, 0.0);
    splats[3u * s + 1u] = p.conic_radius;
    splats[3u * s + 2u] = p.colour;
    intersection_offsets[s] = tile_counts[g];
}
