// GPU structs and counter slots shared by every pass. Each struct mirrors a numpy dtype in
// player/gpu/layouts.py (a test checks that their sizes and offsets agree); no vec3 anywhere.
//
// Id spaces, used in every buffer name `<to>_from_<from>`:
//   gaussian g      in [0, N): the scene's order (the cloud as uploaded)
//   visible v       in [0, V): Gaussians that survived projection, in ascending g
//   sorted s        in [0, V): visible Gaussians ordered by (view depth, g)
//   intersection i  in [0, M): one (tile, s) pair per tile a Gaussian touches; emitted s-major,
//                              then stably sorted by tile, so each tile's list is in depth order

const TILE_SIZE: u32 = 16u;
// A counters-array slot that does not exist: "do not write a total".
const NO_SLOT: u32 = 0xffffffffu;
// Counter slots written on the GPU during a frame.
const SLOT_NUM_VISIBLE: u32 = 0u;        // V
const SLOT_NUM_INTERSECTIONS: u32 = 1u;  // M wanted (may exceed the allocated capacity)

// Sorted splats are stored three rgba32float texels each, 1024 splats per texture row.
const SPLATS_PER_ROW_LOG2: u32 = 10u;
// Intersection lists are stored in r32uint textures 4096 entries wide.
const LIST_ROW_LOG2: u32 = 12u;

struct Camera {
    view_row0: vec4<f32>,   // world-to-camera rotation row 0 | translation x
    view_row1: vec4<f32>,   // row 1 | translation y
    view_row2: vec4<f32>,   // row 2 | translation z
    center: vec4<f32>,      // camera centre in world coordinates, 0
    focal: vec4<f32>,       // fx, fy, cx, cy
    tan_fov: vec4<f32>,     // tan(fovx/2), tan(fovy/2), and 1.3 times each (the Jacobian clamp)
    background: vec4<f32>,  // r, g, b, 0
    image: vec4<u32>,       // width, height, tiles_x, tiles_y
    scene: vec4<u32>,       // num_gaussians N, sh_degree, sh coefficients per Gaussian K, 0
}

// One Gaussian after projection, in gaussian (g) order. Culled Gaussians have an empty rect.
struct Projected {
    xy_depth_opacity: vec4<f32>,  // pixel x, pixel y, view depth z, opacity
    conic_radius: vec4<f32>,      // conic a, b, c, radius in pixels
    colour: vec4<f32>,            // r, g, b, 0
    rect: vec4<u32>,              // tile rect x0, y0, x1, y1 (exclusive ends)
}

// Per-dispatch parameters, one 256-byte-aligned record per dispatch, bound with a dynamic offset.
struct PassParams {
    length: u32,       // element count bound known on the CPU (scan length, sort capacity)
    count_slot: u32,   // counters slot holding the live element count, or NO_SLOT
    total_slot: u32,   // counters slot a scan writes its total to, or NO_SLOT
    shift: u32,        // radix digit shift
    num_blocks: u32,   // radix blocks for `length` (the histogram's row stride)
    segment: u32,      // rasterizer segment index
    capacity: u32,     // allocated intersection entries
    pad0: u32,
}

// Workgroups are dispatched as a 2D grid when one dimension would exceed 65535.
fn linear_workgroup(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.y * nwg.x + wid.x;
}

// The head pose of one frame for the deform stage (uniform): head -> camera [R | t] and q(R).
struct HeadPose {
    rot_row0: vec4<f32>,  // R row 0 | t x
    rot_row1: vec4<f32>,  // R row 1 | t y
    rot_row2: vec4<f32>,  // R row 2 | t z
    quat: vec4<f32>,      // q(R): w, x, y, z
    rel_row0: vec4<f32>,  // the head's motion since the reference pose, M = P P_ref^-1: row 0 | m x
    rel_row1: vec4<f32>,  // M row 1 | m y
    rel_row2: vec4<f32>,  // M row 2 | m z
    rel_quat: vec4<f32>,  // q(M)
    torso_row0: vec4<f32>,  // the torso's motion since the reference pose, [A | s]: row 0 (x -> A x + s)
    torso_row1: vec4<f32>,  // row 1
    torso_row2: vec4<f32>,  // row 2
    counts: vec4<u32>,    // num_gaussians N, num_vertices V, 0, 0
}

// How one Gaussian follows the head ([N], storage, gaussian order; docs/bundle-format.md).
struct GaussianBinding {
    vertices: vec4<u32>,  // bind vertices v0, v1, v2 | group (0 static, 1 rigid head, 2 face)
    weights: vec4<f32>,   // bind weights w0, w1, w2 | follow (static: how far it follows the head)
}
