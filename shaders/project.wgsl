// Projection: one invocation per Gaussian g. Activates the raw parameters, projects the 3D
// covariance with the EWA Jacobian, evaluates SH colour, computes the tile rect and how many of
// its tiles the Gaussian can actually reach, and flags it visible for compaction.

override WORKGROUP: u32 = 64u;
// The scene's SH degree (0-3), a pipeline constant and not a uniform: lavapipe (Mesa 22.3)
// "inlines" uniforms that steer branches by recompiling the shader at every dispatch and never
// frees the copies (0.4 MB a frame, issue 14); a constant is folded once, at pipeline creation.
override SH_DEGREE: u32 = 0u;

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<storage, read> means: array<vec4<f32>>;           // [N] xyz, 0
@group(0) @binding(2) var<storage, read> scales_opacity: array<vec4<f32>>;  // [N] log scale xyz, raw opacity
@group(0) @binding(3) var<storage, read> quats: array<vec4<f32>>;           // [N] w, x, y, z (unnormalised)
@group(0) @binding(4) var<storage, read> sh: array<vec4<f32>>;              // [N * K] rgb, 0
@group(0) @binding(5) var<storage, read_write> projected: array<Projected>; // [N]
@group(0) @binding(6) var<storage, read_write> visible_flags: array<u32>;   // [N] 1 if visible
@group(0) @binding(7) var<storage, read_write> tile_counts: array<u32>;     // [N] tiles reached

fn cull(g: u32) {
    projected[g] = Projected(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<u32>(0u));
    visible_flags[g] = 0u;
    tile_counts[g] = 0u;
}

fn sh_colour(g: u32, dir: vec3<f32>) -> vec3<f32> {
    let k = camera.scene.z;
    let base = g * k;
    var result = SH_C0 * sh[base].xyz;
    let degree = SH_DEGREE;
    if (degree > 0u) {
        let x = dir.x;
        let y = dir.y;
        let z = dir.z;
        result = result - SH_C1 * y * sh[base + 1u].xyz + SH_C1 * z * sh[base + 2u].xyz
            - SH_C1 * x * sh[base + 3u].xyz;
        if (degree > 1u) {
            let xx = x * x;
            let yy = y * y;
            let zz = z * z;
            let xy = x * y;
            let yz = y * z;
            let xz = x * z;
            result = result + SH_C2[0] * xy * sh[base + 4u].xyz + SH_C2[1] * yz * sh[base + 5u].xyz
                + SH_C2[2] * (2.0 * zz - xx - yy) * sh[base + 6u].xyz
                + SH_C2[3] * xz * sh[base + 7u].xyz + SH_C2[4] * (xx - yy) * sh[base + 8u].xyz;
            if (degree > 2u) {
                result = result + SH_C3[0] * y * (3.0 * xx - yy) * sh[base + 9u].xyz
                    + SH_C3[1] * xy * z * sh[base + 10u].xyz
                    + SH_C3[2] * y * (4.0 * zz - xx - yy) * sh[base + 11u].xyz
                    + SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy) * sh[base + 12u].xyz
                    + SH_C3[4] * x * (4.0 * zz - xx - yy) * sh[base + 13u].xyz
                    + SH_C3[5] * z * (xx - yy) * sh[base + 14u].xyz
                    + SH_C3[6] * x * (xx - 3.0 * yy) * sh[base + 15u].xyz;
            }
        }
    }
    return result + vec3<f32>(0.5);
}

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let g = linear_workgroup(wid, nwg) * WORKGROUP + lid;
    if (g >= camera.scene.x) {
        return;
    }
    let mean4 = means[g];
    let so = scales_opacity[g];
    let quat = quats[g];
    // Non-finite parameters are culled here; later checks catch overflow in derived values.
    if (!(all_finite4(mean4) && all_finite4(so) && all_finite4(quat))) {
        cull(g);
        return;
    }
    let mean = mean4.xyz;
    let t = vec3<f32>(dot(camera.view_row0.xyz, mean) + camera.view_row0.w,
                      dot(camera.view_row1.xyz, mean) + camera.view_row1.w,
                      dot(camera.view_row2.xyz, mean) + camera.view_row2.w);
    let opacity = 1.0 / (1.0 + exp(-so.w));
    // Near plane; and a Gaussian whose alpha can never reach 1/255 (alpha <= opacity) adds nothing.
    if (!(t.z > 0.2) || opacity * 1.001 < 1.0 / 255.0) {
        cull(g);
        return;
    }

    // Sigma = R S S R^T with R from the normalised quaternion (w, x, y, z).
    let q = quat / length(quat);
    let w = q.x;
    let x = q.y;
    let y = q.z;
    let z = q.w;
    let r = mat3x3<f32>(  // columns
        vec3<f32>(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
        vec3<f32>(2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
        vec3<f32>(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)));
    let s = exp(so.xyz);
    let m = mat3x3<f32>(r[0] * s.x, r[1] * s.y, r[2] * s.z);  // R S
    let sigma = m * transpose(m);

    // EWA: J evaluated at the view position with x/z, y/z clamped to 1.3 tan(fov/2).
    let lim = camera.tan_fov.zw;
    let txy = clamp(t.xy / t.z, -lim, lim) * t.z;
    let fx = camera.focal.x;
    let fy = camera.focal.y;
    let j0 = vec3<f32>(fx / t.z, 0.0, -(fx * txy.x) / (t.z * t.z));
    let j1 = vec3<f32>(0.0, fy / t.z, -(fy * txy.y) / (t.z * t.z));
    // Rows of T = J W, with W the world-to-camera rotation (rows view_row*).
    let wcol0 = vec3<f32>(camera.view_row0.x, camera.view_row1.x, camera.view_row2.x);
    let wcol1 = vec3<f32>(camera.view_row0.y, camera.view_row1.y, camera.view_row2.y);
    let wcol2 = vec3<f32>(camera.view_row0.z, camera.view_row1.z, camera.view_row2.z);
    let t0 = vec3<f32>(dot(j0, wcol0), dot(j0, wcol1), dot(j0, wcol2));
    let t1 = vec3<f32>(dot(j1, wcol0), dot(j1, wcol1), dot(j1, wcol2));
    let st0 = sigma * t0;
    let st1 = sigma * t1;
    let ca = dot(t0, st0) + 0.3;
    let cb = dot(t0, st1);
    let cc = dot(t1, st1) + 0.3;

    let det = ca * cc - cb * cb;
    if (det == 0.0) {
        cull(g);
        return;
    }
    let conic = vec3<f32>(cc, -cb, ca) / det;
    let mid = 0.5 * (ca + cc);
    let lambda1 = mid + sqrt(max(0.1, mid * mid - det));
    let lambda2 = mid - sqrt(max(0.1, mid * mid - det));
    let radius = ceil(3.0 * sqrt(max(lambda1, lambda2)));
    let xy = vec2<f32>(fx * t.x / t.z + camera.focal.z, fy * t.y / t.z + camera.focal.w);
    if (!(all_finite4(vec4<f32>(conic, radius)) && is_finite(xy.x) && is_finite(xy.y))) {
        cull(g);
        return;
    }
    let rect = tile_rect(xy, radius, camera.image.zw);
    let rect_size = rect.zw - rect.xy;
    if (rect_size.x * rect_size.y == 0u) {
        cull(g);
        return;
    }

    let dir = normalize(mean - camera.center.xyz);
    let colour_raw = sh_colour(g, dir);
    if (!all_finite4(vec4<f32>(colour_raw, 0.0))) {
        cull(g);
        return;
    }
    let colour = max(colour_raw, vec3<f32>(0.0));

    // Count the tiles of the rect the Gaussian reaches (the emit pass repeats the same test).
    var hits = 0u;
    let area = rect_size.x * rect_size.y;
    for (var k = 0u; k < area; k++) {
        let tile = rect.xy + vec2<u32>(k % rect_size.x, k / rect_size.x);
        if (tile_hit(xy, conic, opacity, tile, camera.image.xy)) {
            hits += 1u;
        }
    }
    if (hits == 0u) {  // reaches no pixel with alpha >= 1/255: contributes nothing anywhere
        cull(g);
        return;
    }
    if (hits == 0u) {  // reaches no pixel with alpha >= 1/255: contributes nothing anywhere
        cull(g);
        return;
    }
    projected[g] = Projected(vec4<f32>(xy, t.z, opacity), vec4<f32>(conic, radius),
                             vec4<f32>(colour, 0.0), rect);
    visible_flags[g] = 1u;
    tile_counts[g] = hits;
}
