// The clocks that say which frame to show: the sound being played decides (the audio clock), so the
// picture follows the audio and never the other way round.

// A whole utterance's sound (the static page): frame() is the frame whose 40 ms are playing now.
export class AudioClock {
  constructor(fps) {
    this.fps = fps;
    this.ctx = null;
    this.buffer = null;
    this.t0 = null;
    this.onended = null;
  }

  async load(url) {
    this.ctx = new AudioContext();
    const r = await fetch(url);
    if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
    this.buffer = await this.ctx.decodeAudioData(await r.arrayBuffer());
  }

  async start() {
    await this.ctx.resume();
    const src = this.ctx.createBufferSource();
    src.buffer = this.buffer;
    src.connect(this.ctx.destination);
    this.t0 = this.ctx.currentTime + 0.05;
    src.start(this.t0);
    src.onended = () => this.onended && this.onended();
  }

  // Seconds of the sound played so far (what the listener hears, less the output's latency).
  seconds() {
    if (this.t0 === null) return -1;
    return this.ctx.currentTime - (this.ctx.outputLatency || 0) - this.t0;
  }

  frame() { return Math.floor(this.seconds() * this.fps); }
}

// Live sound that arrives frame by frame (pdgs-serve): each frame's samples are queued right after
// the last; frame() is the newest frame whose sound has begun.
export class SoundQueue {
  constructor(rate = 16000) {
    this.rate = rate;
    this.ctx = null;
    this.playAt = 0;
    this.starts = [];  // [frame index, start time] in order
  }

  push(index, pcm) {
    if (!this.ctx) this.ctx = new AudioContext({ sampleRate: this.rate });
    const buf = this.ctx.createBuffer(1, pcm.length, this.rate), ch = buf.getChannelData(0);
    for (let i = 0; i < pcm.length; i++) ch[i] = pcm[i] / 32768;
    const src = this.ctx.createBufferSource();
    src.buffer = buf;
    src.connect(this.ctx.destination);
    this.playAt = Math.max(this.playAt, this.ctx.currentTime + 0.05);
    src.start(this.playAt);
    this.starts.push([index, this.playAt]);
    this.playAt += buf.duration;
  }

  // The newest frame whose sound has begun (-1: none yet); older entries are dropped.
  frame() {
    if (!this.ctx) return -1;
    const now = this.ctx.currentTime - (this.ctx.outputLatency || 0);
    let k = -1;
    while (k + 1 < this.starts.length && this.starts[k + 1][1] <= now) k += 1;
    if (k < 0) return -1;
    const index = this.starts[k][0];
    this.starts.splice(0, k);
    return index;
  }
}
