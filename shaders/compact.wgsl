// Compaction: visible Gaussians to the visible space, in ascending g (prefix sums, not atomics,
// so the order is deterministic), with their depth as the sort key.

override WORKGROUP: u32 = 64u;

@group(0) @binding(0) var<uniform> params: PassParams;                     // length = N
@group(0) @binding(1) var<storage, read> projected: array<Projected>;     // [N]
@group(0) @binding(2) var<storage, read> visible_from_gaussian: array<u32>;  // [N] scanned flags
@group(0) @binding(3) var<storage, read_write> depth_keys: array<u32>;     // [V]
@group(0) @binding(4) var<storage, read_write> gaussian_from_visible: array<u32>;  // [V]

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let g = linear_workgroup(wid, nwg) * WORKGROUP + lid;
    if (g >= params.length) {
        return;
    }
    let rect = projected[g].rect;
    if (rect.z <= rect.x || rect.w <= rect.y) {
        return;
    }
    let v = visible_from_gaussian[g];
    // Depth > 0.2 here, and positive floats order like their bit patterns.
    depth_keys[v] = bitcast<u32>(projected[g].xy_depth_opacity.z);
    gaussian_from_visible[v] = g;
}
