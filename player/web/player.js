// The embeddable avatar player: the WebGPU device, the shaders (shaders.json), the avatar
// (avatar.json + avatar.bin) and a canvas; drawFrame(motion) draws one frame's motion on it.
import { loadAvatar } from "./avatar.js";
import { PageError, loadShaders, requestDevice } from "./gpu.js";
import { Renderer } from "./renderer.js";

export { PageError };

// -> { renderer, meta, adapter, drawFrame(frame) -> ms, readPixels() }; onError(message) for GPU
// errors that come later (a lost device, a validation error).
export async function createPlayer({ shadersUrl, avatarUrl, canvas, onError = () => {} }) {
  const [{ adapter, device }, shaders, avatar] = await Promise.all([requestDevice(), loadShaders(shadersUrl),
                                                                    loadAvatar(avatarUrl)]);
  device.lost.then((info) => onError(`the GPU device was lost (${info.message || info.reason})`));
  device.addEventListener("uncapturederror", (e) => onError(`GPU error: ${e.error.message.split("\n")[0]}`));
  device.pushErrorScope("validation");
  const renderer = new Renderer(device, shaders, avatar);
  if (canvas) renderer.attachCanvas(canvas);
  await renderer.render();  // compiles the pipelines: the first frame is not on the clock
  const err = await device.popErrorScope();
  if (err) throw new PageError(`the renderer does not run on this GPU: ${err.message.split("\n")[0]}`);
  return {
    renderer, adapter, meta: avatar.meta,
    // frame: motion.js's decodeFrame() result, or null for the reference pose
    async drawFrame(frame) {
      const t0 = performance.now();
      if (frame) renderer.setFrame(frame.deform, frame.pose, frame.torso);
      else if (renderer.reference) renderer.setFrame(null, renderer.reference, null);
      await renderer.render();
      return performance.now() - t0;
    },
    readPixels: () => renderer.readPixels(),
  };
}
