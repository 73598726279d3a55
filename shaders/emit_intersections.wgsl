// Emit: one entry per (tile, sorted Gaussian) pair, in s order, at the offsets the scan gave.
// Packed keys hold (tile << SORTED_BITS) | s, so a stable sort of the tile bits alone yields
// per-tile lists in depth order; otherwise keys hold the tile and values hold s.

override WORKGROUP: u32 = 64u;
override PACKED: bool = true;
override SORTED_BITS: u32 = 21u;

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<uniform> params: PassParams;                    // length = N, capacity
@group(0) @binding(2) var<storage, read> counters: array<u32>;
@group(0) @binding(3) var splat_tex: texture_2d<f32>;
@group(0) @binding(4) var<storage, read> intersection_offsets: array<u32>;  // [N] scanned
@group(0) @binding(5) var<storage, read_write> keys: array<u32>;           // [capacity]
@group(0) @binding(6) var<storage, read_write> values: array<u32>;         // [capacity] unless PACKED

fn splat_texel(s: u32, k: u32) -> vec4<f32> {
    let per_row = 1u << SPLATS_PER_ROW_LOG2;
    return textureLoad(splat_tex, vec2<u32>((s & (per_row - 1u)) * 3u + k, s >> SPLATS_PER_ROW_LOG2), 0);
}

fn write_entry(i: u32, tile: u32, s: u32) {
    if (i >= params.capacity) {
        return;  // the host grows the buffers and renders the frame again
    }
    if (PACKED) {
        keys[i] = (tile << SORTED_BITS) | s;
    } else {
        keys[i] = tile;
        values[i] = s;
    }
}

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let s = linear_workgroup(wid, nwg) * WORKGROUP + lid;
    let num_visible = counters[SLOT_NUM_VISIBLE];
    if (s >= num_visible || s >= params.length) {
        return;
    }
    var i = intersection_offsets[s];
    var stop = counters[SLOT_NUM_INTERSECTIONS];
    if (s + 1u < num_visible) {
        stop = intersection_offsets[s + 1u];
    }
    let t0 = splat_texel(s, 0u);
    let t1 = splat_texel(s, 1u);
    let rect = tile_rect(t0.xy, t1.w, camera.image.zw);
    let size = rect.zw - rect.xy;
    let area = size.x * size.y;
    for (var k = 0u; k < area; k++) {
        let tile = rect.xy + vec2<u32>(k % size.x, k / size.x);
        if (i < stop && tile_hit(t0.xy, t1.xyz, t0.z, tile, camera.image.xy)) {
            write_entry(i, tile.y * camera.image.z + tile.x, s);
            i += 1u;
        }
    }
    // Should this compilation of the tile test disagree with the projection's count, fill the
    // reserved slots with a tile id past the grid: they sort last and no tile range includes them.
    let sentinel = camera.image.z * camera.image.w;
    for (; i < stop; i++) {
        write_entry(i, sentinel, s);
    }
}
