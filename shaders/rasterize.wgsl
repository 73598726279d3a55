// Rasterizer: one workgroup per 16x16 tile, each invocation STRIPS horizontal strips of 4 pixels
// (vec4 lanes), walking the tile's depth-ordered list with the reference's pixel loop.
//
// The list is walked in segments of at most SEGMENT entries per dispatch, because lavapipe
// silently stops any invocation after 65,535 loop iterations. C and T carry over in `state`
// between segment dispatches (T negated once a pixel has stopped); every segment that touches a
// tile writes its image pixels, so the last one leaves the final value.

override SEGMENT: u32 = 60000u;
override LIST_MASK: u32 = 0xffffffffu;  // list entry & LIST_MASK is the sorted id s
override CHECK_EVERY: u32 = 32u;        // entries between checks that the whole tile is done
// Strips of 4 pixels per invocation (1, 2, 4, or 8 = two whole rows): more pixels per invocation
// share each texel load, which is what costs on a CPU driver; one strip suits a real GPU better.
override STRIPS: u32 = 2u;

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<uniform> params: PassParams;                  // segment
@group(0) @binding(2) var<storage, read> tile_ranges: array<vec2<u32>>;  // [tiles]
@group(0) @binding(3) var sorted_from_intersection: texture_2d<u32>;  // tile-sorted list, packed or plain s
@group(0) @binding(4) var splat_tex: texture_2d<f32>;                   // sorted splats
@group(0) @binding(5) var<storage, read_write> state: array<vec4<f32>>;  // [H * W] r, g, b, +-T
@group(0) @binding(6) var<storage, read_write> image: array<vec4<f32>>;  // [H * W] r, g, b, alpha

var<workgroup> any_live: atomic<u32>;

// Four horizontally adjacent pixels, one per vec4 lane.
struct Strip {
    x0: u32,
    inside: vec4<bool>,
    live: vec4<bool>,
    t: vec4<f32>,
    r: vec4<f32>,
    g: vec4<f32>,
    b: vec4<f32>,
}

fn strip_start(x0: u32, y: u32) -> Strip {
    let inside = (vec4<u32>(x0) + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(camera.image.x))
        & vec4<bool>(y < camera.image.y);
    var s = Strip(x0, inside, inside, vec4<f32>(1.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    if (params.segment > 0u) {
        let first = y * camera.image.x + x0;
        for (var k = 0u; k < 4u; k++) {
            if (inside[k]) {
                let st = state[first + k];
                s.r[k] = st.x;
                s.g[k] = st.y;
                s.b[k] = st.z;
                s.t[k] = abs(st.w);
                s.live[k] = st.w > 0.0;
            }
        }
    }
    return s;
}

// The reference pixel loop body for one Gaussian, on four pixels at once.
fn blend(s: ptr<function, Strip>, py: f32, xy_o: vec4<f32>, conic: vec4<f32>, colour: vec4<f32>) {
    let px = vec4<f32>(f32((*s).x0)) + vec4<f32>(0.0, 1.0, 2.0, 3.0);
    let dx = vec4<f32>(xy_o.x) - px;
    let dy = xy_o.y - py;
    let power = -0.5 * (conic.x * dx * dx + vec4<f32>(conic.z * dy * dy)) - conic.y * dx * dy;
    let alpha = min(vec4<f32>(0.99), xy_o.z * exp(power));
    let contributes = (*s).live & (power <= vec4<f32>(0.0)) & (alpha >= vec4<f32>(1.0 / 255.0));
    let t = (*s).t;
    let test_t = t * (vec4<f32>(1.0) - alpha);
    let stops = contributes & (test_t < vec4<f32>(0.0001));
    let adds = contributes & !stops;
    (*s).r = select((*s).r, (*s).r + colour.x * alpha * t, adds);
    (*s).g = select((*s).g, (*s).g + colour.y * alpha * t, adds);
    (*s).b = select((*s).b, (*s).b + colour.z * alpha * t, adds);
    (*s).t = select(t, test_t, adds);
    (*s).live = (*s).live & !stops;
}

fn strip_finish(s: Strip, y: u32, more: bool) {
    let first = y * camera.image.x + s.x0;
    let bg = camera.background.xyz;
    for (var k = 0u; k < 4u; k++) {
        if (s.inside[k]) {
            if (more) {
                state[first + k] = vec4<f32>(s.r[k], s.g[k], s.b[k], select(-s.t[k], s.t[k], s.live[k]));
            }
            image[first + k] = vec4<f32>(vec3<f32>(s.r[k], s.g[k], s.b[k]) + s.t[k] * bg, 1.0 - s.t[k]);
        }
    }
}

@compute @workgroup_size(64u / STRIPS)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let range = tile_ranges[wid.y * camera.image.z + wid.x];
    let begin = range.x + params.segment * SEGMENT;
    // Segment 0 always runs: it writes the background of empty tiles.
    if (params.segment > 0u && begin >= range.y) {
        return;
    }
    let stop = min(range.y, begin + SEGMENT);
    let per_row = max(4u / STRIPS, 1u);  // invocations per tile row
    let rows = max(STRIPS / 4u, 1u);      // tile rows per invocation
    let x0 = wid.x * TILE_SIZE + (lid % per_row) * 4u * min(STRIPS, 4u);
    let y = wid.y * TILE_SIZE + (lid / per_row) * rows;
    let py = f32(y);
    let py1 = py + 1.0;
    var s0 = strip_start(x0, y);
    var s1 = s0;
    var s2 = s0;
    var s3 = s0;
    var s4 = s0;
    var s5 = s0;
    var s6 = s0;
    var s7 = s0;
    if (STRIPS > 1u) {
        s1 = strip_start(x0 + 4u, y);
    }
    if (STRIPS > 2u) {
        s2 = strip_start(x0 + 8u, y);
        s3 = strip_start(x0 + 12u, y);
    }
    if (STRIPS > 4u) {
        s4 = strip_start(x0, y + 1u);
        s5 = strip_start(x0 + 4u, y + 1u);
        s6 = strip_start(x0 + 8u, y + 1u);
        s7 = strip_start(x0 + 12u, y + 1u);
    }

    for (var i = begin; i < stop; i++) {
        var live = any(s0.live);
        if (STRIPS > 1u) {
            live = live || any(s1.live);
        }
        if (STRIPS > 2u) {
            live = live || any(s2.live) || any(s3.live);
        }
        if (STRIPS > 4u) {
            live = live || any(s4.live) || any(s5.live) || any(s6.live) || any(s7.live);
        }
        if (live) {
            let s = textureLoad(sorted_from_intersection, vec2<u32>(i & ((1u << LIST_ROW_LOG2) - 1u), i >> LIST_ROW_LOG2), 0).x
                & LIST_MASK;
            let col = (s & ((1u << SPLATS_PER_ROW_LOG2) - 1u)) * 3u;
            let row = s >> SPLATS_PER_ROW_LOG2;
            let xy_o = textureLoad(splat_tex, vec2<u32>(col, row), 0);
            let conic = textureLoad(splat_tex, vec2<u32>(col + 1u, row), 0);
            let colour = textureLoad(splat_tex, vec2<u32>(col + 2u, row), 0);
            blend(&s0, py, xy_o, conic, colour);
            if (STRIPS > 1u) {
                blend(&s1, py, xy_o, conic, colour);
            }
            if (STRIPS > 2u) {
                blend(&s2, py, xy_o, conic, colour);
                blend(&s3, py, xy_o, conic, colour);
            }
            if (STRIPS > 4u) {
                blend(&s4, py1, xy_o, conic, colour);
                blend(&s5, py1, xy_o, conic, colour);
                blend(&s6, py1, xy_o, conic, colour);
                blend(&s7, py1, xy_o, conic, colour);
            }
        }
        if ((i - begin) % CHECK_EVERY == CHECK_EVERY - 1u) {
            // Stop the whole tile once every pixel has stopped (uniform control flow here).
            workgroupBarrier();
            atomicStore(&any_live, 0u);
            workgroupBarrier();
            if (live) {
                atomicStore(&any_live, 1u);
            }
            if (workgroupUniformLoad(&any_live) == 0u) {
                break;
            }
        }
    }

    let more = stop < range.y;
    strip_finish(s0, y, more);
    if (STRIPS > 1u) {
        strip_finish(s1, y, more);
    }
    if (STRIPS > 2u) {
        strip_finish(s2, y, more);
        strip_finish(s3, y, more);
    }
    if (STRIPS > 4u) {
        strip_finish(s4, y + 1u, more);
        strip_finish(s5, y + 1u, more);
        strip_finish(s6, y + 1u, more);
        strip_finish(s7, y + 1u, more);
    }
}
