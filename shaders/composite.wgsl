// Composite: the rendered avatar over the bundle's plate, as 8-bit RGBA pixels, one invocation per
// pixel. The browser player runs it after `rasterize` and copies `pixels` to its canvas; it is the
// Python player's numpy composite (pdgs.player.play.BundlePlayer.composite, then pdgs.pixels.to_rgb8):
// clip(rgb + (1 - alpha) * plate, 0, 1), times 255, rounded half to even.

override WORKGROUP: u32 = 64u;
// u32 pixels per row of `pixels`: the width rounded up to 64, as a buffer-to-texture copy needs.
override ROW_STRIDE: u32 = 256u;

@group(0) @binding(0) var<uniform> camera: Camera;
@group(0) @binding(1) var<storage, read> image: array<vec4<f32>>;       // [H * W] r, g, b, alpha
@group(0) @binding(2) var<storage, read> plate: array<vec4<f32>>;       // [H * W] r, g, b, 0 in [0, 1]
@group(0) @binding(3) var<storage, read_write> pixels: array<u32>;      // [H * ROW_STRIDE] RGBA8, r lowest

@compute @workgroup_size(WORKGROUP)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let p = linear_workgroup(wid, nwg) * WORKGROUP + lid;
    let width = camera.image.x;
    if (p >= width * camera.image.y) {
        return;
    }
    let px = image[p];
    let over = clamp(px.xyz + (1.0 - px.w) * plate[p].xyz, vec3<f32>(0.0), vec3<f32>(1.0));
    // round() is half to even, as numpy's rint
    let rgb = vec3<u32>(round(over * 255.0));
    pixels[(p / width) * ROW_STRIDE + p % width] = rgb.x | (rgb.y << 8u) | (rgb.z << 16u) | (255u << 24u);
}
