// Stage deform: pose the canonical Gaussians for one frame, before `project` in the same encoder
// (docs/bundle-format.md, "Posing"). Static Gaussians keep their camera-space values, moved by
// their follow weight f part of the way the head moved since the reference pose (M, q(M)) and by
// 1 - f the way the torso moved ([A | s], an affine map); rigid and face Gaussians are head-space
// values moved by the frame's head pose, face ones first displaced by their three bound mesh
// vertices' motion. Scales, opacities and SH never change.

override WORKGROUP: u32 = 64u;

@group(0) @binding(0) var<uniform> pose: HeadPose;
@group(0) @binding(1) var<storage, read> canonical_means: array<vec4<f32>>;  // [N] xyz, 0 (head space for groups 1-2)
@group(0) @binding(2) var<storage, read> canonical_quats: array<vec4<f32>>;  // [N] w, x, y, z
@group(0) @binding(3) var<storage, read> bindings: array<GaussianBinding>;   // [N]
@group(0) @binding(4) var<storage, read> vertex_offsets: array<vec4<f32>>;   // [V] xyz, 0: this frame's D
@group(0) @binding(5) var<storage, read_write> means: array<vec4<f32>>;      // [N] the renderer's
@group(0) @binding(6) var<storage, read_write> quats: array<vec4<f32>>;      // [N] the renderer's

// Group ids: pdgs.groups (tests/core/test_groups.py checks these equal the Python values).
const GROUP_STATIC: u32 = 0u;
const GROUP_FACE: u32 = 2u;

// Hamilton product a * b, (w, x, y, z).
fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(
        a.x * b.x - a.y * b.y - a.z * b.z - a.w * b.w,
        a.x * b.y + a.y * b.x + a.z * b.w - a.w * b.z,
        a.x * b.z - a.y * b.w + a.z * b.x + a.w * b.y,
        a.x * b.w + a.y * b.z - a.z * b.y + a.w * b.x,
    );
}

fn vertex_offset(v: u32) -> vec3<f32> {
    // A corrupt index must not read past the buffer: clamp it to the last vertex.
    return vertex_offsets[min(v, pose.counts.y - 1u)].xyz;
}

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let g = linear_workgroup(wid, nwg) * WORKGROUP + lid;
    if (g >= pose.counts.x) {
        return;
    }
    let b = bindings[g];
    let group = b.vertices.w;
    var x = canonical_means[g].xyz;
    let q = canonical_quats[g];
    if (group == GROUP_STATIC) {
        let f = b.weights.w;
        // what does not follow the head follows the torso
        let by_torso = vec3<f32>(dot(pose.torso_row0.xyz, x) + pose.torso_row0.w,
                                 dot(pose.torso_row1.xyz, x) + pose.torso_row1.w,
                                 dot(pose.torso_row2.xyz, x) + pose.torso_row2.w);
        let with_torso = x + (1.0 - f) * (by_torso - x);
        if (f > 0.0) {  // follow the head: x + f (M x + m - x), nlerp(1, q(M), f) * q
            let moved = vec3<f32>(dot(pose.rel_row0.xyz, x) + pose.rel_row0.w,
                                  dot(pose.rel_row1.xyz, x) + pose.rel_row1.w,
                                  dot(pose.rel_row2.xyz, x) + pose.rel_row2.w);
            let blend = (1.0 - f) * vec4<f32>(1.0, 0.0, 0.0, 0.0) + f * pose.rel_quat;
            means[g] = vec4<f32>(with_torso + f * (moved - x), 0.0);
            quats[g] = quat_mul(normalize(blend), q);
        } else {
            means[g] = vec4<f32>(with_torso, 0.0);
            quats[g] = q;
        }
        return;
    }
    if (group == GROUP_FACE && pose.counts.y > 0u) {
        x += b.weights.x * vertex_offset(b.vertices.x) + b.weights.y * vertex_offset(b.vertices.y)
            + b.weights.z * vertex_offset(b.vertices.z);
    }
    let posed = vec3<f32>(dot(pose.rot_row0.xyz, x) + pose.rot_row0.w, dot(pose.rot_row1.xyz, x) + pose.rot_row1.w,
                          dot(pose.rot_row2.xyz, x) + pose.rot_row2.w);
    means[g] = vec4<f32>(posed, 0.0);
    quats[g] = quat_mul(pose.quat, q);
}
