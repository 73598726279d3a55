// Tile ranges: where each tile's list starts and ends in the tile-sorted intersection list.
// The range buffer is cleared to zero before this pass, so empty tiles read (0, 0).

override WORKGROUP: u32 = 64u;
override TILE_SHIFT: u32 = 21u;  // key >> TILE_SHIFT is the tile

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<uniform> params: PassParams;                   // length = capacity
@group(0) @binding(2) var<storage, read> counters: array<u32>;
@group(0) @binding(3) var<storage, read> keys: array<u32>;               // [M] tile-sorted
@group(0) @binding(4) var<storage, read_write> tile_ranges: array<vec2<u32>>;  // [tiles]

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wid, nwg) * WORKGROUP + lid;
    let m = min(counters[SLOT_NUM_INTERSECTIONS], params.length);
    if (i >= m) {
        return;
    }
    let tile = keys[i] >> TILE_SHIFT;
    if (tile >= camera.image.z * camera.image.w) {
        return;
    }
    if (i == 0u || (keys[i - 1u] >> TILE_SHIFT) != tile) {
        tile_ranges[tile].x = i;
    }
    if (i + 1u == m || (keys[i + 1u] >> TILE_SHIFT) != tile) {
        tile_ranges[tile].y = i + 1u;
    }
}
