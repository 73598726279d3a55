// The static page of one utterance (pdgs-play --web): plays every frame's motion with its sound, the
// frame shown being the one the audio clock says; ?frame=N draws frame N at 1:1 and stops; ?bench=K
// renders K frames back to back and records their times. State: document.body.dataset.state.
import { AudioClock } from "./clock.js";
import { decodeFrame } from "./motion.js";
import { PageError, createPlayer } from "./player.js";

const params = new URLSearchParams(location.search);
const canvas = document.getElementById("view"), button = document.getElementById("play");
const statusLine = document.getElementById("status"), statsLine = document.getElementById("stats");
const page = window.pdgsPage = { state: "loading", error: null, stats: null, bench: null, adapter: null };

function setState(state, text) {
  page.state = state;
  document.body.dataset.state = state;
  statusLine.textContent = text || state;
}

function fail(message) {
  if (page.state.startsWith("error")) return;
  page.error = message;
  setState(`error: ${message}`);
}

async function fetchJson(url) {
  const r = await fetch(url);
  if (!r.ok) throw new PageError(`cannot load the page: ${url} is missing (HTTP ${r.status})`);
  return r.json();
}

const percentile = (xs, p) => {
  if (!xs.length) return null;
  const s = [...xs].sort((a, b) => a - b), k = (s.length - 1) * p, lo = Math.floor(k), hi = Math.ceil(k);
  return s[lo] + (s[hi] - s[lo]) * (k - lo);
};

class WallClock {  // when the utterance has no sound
  constructor(fps) { this.fps = fps; this.t0 = null; }
  async start() { this.t0 = performance.now(); }
  seconds() { return this.t0 === null ? -1 : (performance.now() - this.t0) / 1000; }
}

async function main() {
  const play = await fetchJson("play.json");
  if (play.kind !== "pdgs-web-play" || play.version !== 1) {
    throw new PageError(`play.json is ${play.kind} version ${play.version}; this page reads pdgs-web-play version 1`);
  }
  const player = await createPlayer({ shadersUrl: play.shaders, avatarUrl: play.avatar, canvas, onError: fail });
  page.adapter = player.adapter.info ? { vendor: player.adapter.info.vendor, architecture: player.adapter.info.architecture } : null;
  let motion = null;
  if (play.frames) {
    const r = await fetch(play.motion);
    if (!r.ok) throw new PageError(`cannot load the motion: ${play.motion} is missing (HTTP ${r.status})`);
    motion = await r.arrayBuffer();
    if (motion.byteLength !== play.frames * play.frame_bytes) {
      throw new PageError(`${play.motion}: ${motion.byteLength} bytes, play.json says ${play.frames} frames of ${play.frame_bytes}`);
    }
  }
  const frameAt = (i) => (motion ? decodeFrame(motion, i * play.frame_bytes, play.frame_bytes) : null);
  page.read = async () => {  // the drawn frame's RGBA8 pixels, base64 (tests)
    const px = await player.readPixels();
    let text = "";
    for (let i = 0; i < px.length; i += 8192) text += String.fromCharCode.apply(null, px.subarray(i, i + 8192));
    return btoa(text);
  };

  if (params.has("frame")) {
    const n = Number(params.get("frame"));
    const count = Math.max(play.frames, 1);
    if (!Number.isInteger(n) || n < 0 || n >= count) {
      throw new PageError(`?frame=${params.get("frame")}: this utterance has ${count} frames (0 to ${count - 1})`);
    }
    document.body.classList.add("frame-mode");
    canvas.style.width = `${canvas.width}px`;
    canvas.style.height = `${canvas.height}px`;
    await player.drawFrame(frameAt(n));
    document.body.dataset.frame = String(n);
    setState("ready", `frame ${n} of ${count}`);
    return;
  }
  if (params.has("bench")) {
    const k = Math.max(1, Number(params.get("bench")) || 50), times = [];
    for (let i = 0; i < k; i++) times.push(await player.drawFrame(frameAt(i % Math.max(play.frames, 1))));
    page.bench = { frames: k, ms: times, p50: percentile(times, 0.5), p95: percentile(times, 0.95) };
    setState("ready", `bench: ${k} frames, p50 ${page.bench.p50.toFixed(1)} ms, p95 ${page.bench.p95.toFixed(1)} ms`);
    return;
  }
  await player.drawFrame(frameAt(0));
  const clock = play.audio ? new AudioClock(play.fps) : new WallClock(play.fps);
  if (play.audio) await clock.load(play.audio);
  const stats = page.stats = { shown: 0, render_ms: [], lag_frames: [], targets: [], frames: play.frames };
  const showStats = () => {
    statsLine.textContent = `${stats.shown} of ${play.frames} frames drawn, render p50 ${percentile(stats.render_ms, 0.5)?.toFixed(1)} ms`
      + `, p95 ${percentile(stats.render_ms, 0.95)?.toFixed(1)} ms; the audio clock's frame when it appears minus the `
      + `frame drawn: p50 ${percentile(stats.lag_frames, 0.5)}, max ${Math.max(0, ...stats.lag_frames)}`;
  };
  async function run() {
    button.disabled = true;
    await clock.start();
    setState("playing", `playing ${play.name}`);
    const end = play.frames / play.fps;
    while (clock.seconds() < end) {
      // the frame the audio clock says now; it appears one render time later
      const target = Math.min(play.frames - 1, Math.max(0, Math.floor(clock.seconds() * play.fps)));
      const ms = await player.drawFrame(frameAt(target));
      stats.targets.push(target);
      stats.lag_frames.push(Math.floor(clock.seconds() * play.fps) - target);
      stats.shown += 1;
      stats.render_ms.push(ms);
      if (stats.shown % 10 === 0) showStats();
      await new Promise(requestAnimationFrame);
    }
    showStats();
    setState("ended", `ended: ${stats.shown} frames drawn for ${play.frames}`);
    button.disabled = false;
  }
  button.onclick = () => run().catch((e) => fail(e.message));
  button.disabled = false;
  setState("ready", `${play.name}: ${play.frames} frames, press Play`);
  if (params.get("autoplay") === "1") button.onclick();
}

main().catch((e) => fail(e instanceof PageError ? e.message : `${e.name}: ${e.message}`));
