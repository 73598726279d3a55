// Rasterizer: one workgroup per 16x16 tile, each invocation a horizontal strip of 4 pixels
// (vec4 lanes), walking the tile's depth-ordered list with the reference's pixel loop.
//
// The list is walked in segments of at most SEGMENT entries per dispatch, because lavapipe
// silently stops any invocation after 65,535 loop iterations. C and T carry over in `state`
// between segment dispatches (T negated once a pixel has stopped); every segment that touches a
// tile writes its image pixels, so the last one leaves the final value.

override SEGMENT: u32 = 60000u;
override LIST_MASK: u32 = 0xffffffffu;  // list entry & LIST_MASK is the sorted id s
override CHECK_EVERY: u32 = 32u;        // entries between checks that the whole tile is done

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<uniform> params: PassParams;                  // segment
@group(0) @binding(2) var<storage, read> tile_ranges: array<vec2<u32>>;  // [tiles]
@group(0) @binding(3) var list_tex: texture_2d<u32>;                    // intersection list
@group(0) @binding(4) var splat_tex: texture_2d<f32>;                   // sorted splats
@group(0) @binding(5) var<storage, read_write> state: array<vec4<f32>>;  // [H * W] r, g, b, +-T
@group(0) @binding(6) var<storage, read_write> image: array<vec4<f32>>;  // [H * W] r, g, b, alpha

var<workgroup> any_active: atomic<u32>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let tiles_x = camera.image.z;
    let range = tile_ranges[wid.y * tiles_x + wid.x];
    let begin = range.x + params.segment * SEGMENT;
    // Segment 0 always runs: it writes the background of empty tiles.
    if (params.segment > 0u && begin >= range.y) {
        return;
    }
    let stop = min(range.y, begin + SEGMENT);
    let width = camera.image.x;
    let height = camera.image.y;
    let x0 = wid.x * TILE_SIZE + (lid % 4u) * 4u;
    let y = wid.y * TILE_SIZE + lid / 4u;
    let px = vec4<f32>(f32(x0)) + vec4<f32>(0.0, 1.0, 2.0, 3.0);
    let py = f32(y);
    let inside = (vec4<u32>(x0) + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(width)) & vec4<bool>(y < height);
    let first = y * width + x0;

    var t = vec4<f32>(1.0);
    var cr = vec4<f32>(0.0);
    var cg = vec4<f32>(0.0);
    var cb = vec4<f32>(0.0);
    var live = inside;
    if (params.segment > 0u) {
        for (var k = 0u; k < 4u; k++) {
            if (inside[k]) {
                let st = state[first + k];
                cr[k] = st.x;
                cg[k] = st.y;
                cb[k] = st.z;
                t[k] = abs(st.w);
                live[k] = st.w > 0.0;
            }
        }
    }

    for (var i = begin; i < stop; i++) {
        if (any(live)) {
            let s = textureLoad(list_tex, vec2<u32>(i & ((1u << LIST_ROW_LOG2) - 1u), i >> LIST_ROW_LOG2), 0).x
                & LIST_MASK;
            let col = (s & ((1u << SPLATS_PER_ROW_LOG2) - 1u)) * 3u;
            let row = s >> SPLATS_PER_ROW_LOG2;
            let xy_o = textureLoad(splat_tex, vec2<u32>(col, row), 0);
            let conic = textureLoad(splat_tex, vec2<u32>(col + 1u, row), 0);
            let colour = textureLoad(splat_tex, vec2<u32>(col + 2u, row), 0);
            let dx = vec4<f32>(xy_o.x) - px;
            let dy = xy_o.y - py;
            let power = -0.5 * (conic.x * dx * dx + vec4<f32>(conic.z * dy * dy)) - conic.y * dx * dy;
            let alpha = min(vec4<f32>(0.99), xy_o.z * exp(power));
            let contributes = live & (power <= vec4<f32>(0.0)) & (alpha >= vec4<f32>(1.0 / 255.0));
            let test_t = t * (vec4<f32>(1.0) - alpha);
            let stops = contributes & (test_t < vec4<f32>(0.0001));
            let adds = contributes & !stops;
            cr = select(cr, cr + colour.x * alpha * t, adds);
            cg = select(cg, cg + colour.y * alpha * t, adds);
            cb = select(cb, cb + colour.z * alpha * t, adds);
            t = select(t, test_t, adds);
            live = live & !stops;
        }
        if ((i - begin) % CHECK_EVERY == CHECK_EVERY - 1u) {
            // Stop the whole tile once every pixel has stopped (uniform control flow here).
            workgroupBarrier();
            atomicStore(&any_active, 0u);
            workgroupBarrier();
            if (any(live)) {
                atomicStore(&any_active, 1u);
            }
            if (workgroupUniformLoad(&any_active) == 0u) {
                break;
            }
        }
    }

    let more = stop < range.y;
    let bg = camera.background.xyz;
    for (var k = 0u; k < 4u; k++) {
        if (inside[k]) {
            if (more) {
                state[first + k] = vec4<f32>(cr[k], cg[k], cb[k], select(-t[k], t[k], live[k]));
            }
            image[first + k] = vec4<f32>(vec3<f32>(cr[k], cg[k], cb[k]) + t[k] * bg, 1.0 - t[k]);
        }
    }
}
