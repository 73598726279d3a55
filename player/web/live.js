// pdgs-serve's page, rendering in the browser: the avatar from /avatar.json, the shaders from
// /shaders.json, each motion frame drawn when its sound begins; while a render is in progress the
// newest due frame waits and older ones are dropped, so the picture never lags the sound.
import { decodeFrame } from "./motion.js";
import { createPlayer } from "./player.js";

// -> null when this browser cannot render (no WebGPU, no adapter, a failing pipeline): the page
// then asks for server-rendered video.
export async function createLiveView(canvas, onError) {
  let player;
  try {
    player = await createPlayer({ shadersUrl: "/shaders.json", avatarUrl: "/avatar.json", canvas, onError });
  } catch (e) {
    console.log(`pdgs: rendering on the server instead: ${e.message}`);
    return { unavailable: e.message };
  }
  let busy = false, waiting = null;
  const view = { renderMs: [], drawn: 0, dropped: 0, onDrawn: () => {}, adapter: player.adapter.info?.architecture || "" };
  async function drain() {
    busy = true;
    while (waiting) {
      const frame = waiting;
      waiting = null;
      try {
        view.renderMs.push(await player.drawFrame(frame));
      } catch (e) {
        onError(e.message);
        break;
      }
      view.drawn += 1;
      view.onDrawn(frame.index);
    }
    busy = false;
  }
  view.decode = (buffer) => decodeFrame(buffer);
  view.show = (frame) => {  // the frame whose sound begins now
    if (waiting) view.dropped += 1;
    waiting = frame;
    if (!busy) drain();
  };
  return view;
}
