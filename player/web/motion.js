// Decoding a binary motion frame (player/motion_frames.py, docs/live.md "Motion frames"): one frame's
// deformation D, head pose and torso motion, and optionally its 640 samples of sound.

const MAGIC = 0x464d4450;  // "PDMF" little-endian
export const HEADER_BYTES = 208;

function halfToFloat(h) {
  const s = h & 0x8000 ? -1 : 1, e = (h >> 10) & 0x1f, m = h & 0x3ff;
  if (e === 0) return s * m * 2 ** -24;
  if (e === 31) return m ? NaN : s * Infinity;
  return s * (1 + m / 1024) * 2 ** (e - 15);
}

// buffer: ArrayBuffer, offset: where the frame starts. -> { index, deform Float32Array [V * 3],
// pose [16] (row-major, head -> camera), torso [12] ([A | s]), samples Int16Array | null, bytes }.
// Throws an Error with one line when the bytes are not a motion frame.
export function decodeFrame(buffer, offset = 0, length = buffer.byteLength - offset) {
  if (length < HEADER_BYTES) throw new Error(`a motion frame has at least ${HEADER_BYTES} bytes, got ${length}`);
  const dv = new DataView(buffer, offset, length);
  if (dv.getUint32(0, true) !== MAGIC) throw new Error("not a motion frame (bad magic)");
  const index = dv.getUint32(4, true), v = dv.getUint16(8, true), enc = dv.getUint8(10), s = dv.getUint16(12, true);
  const width = enc === 1 ? 4 : enc === 2 ? 2 : 0;
  if (!width) throw new Error(`motion frame ${index}: unknown deformation encoding ${enc}`);
  const bytes = HEADER_BYTES + 3 * v * width + 2 * s;
  if (length < bytes) throw new Error(`motion frame ${index}: ${length} bytes, its header says ${bytes}`);
  const pose = new Array(16).fill(0);
  for (let i = 0; i < 12; i++) pose[i] = dv.getFloat64(16 + 8 * i, true);
  pose[15] = 1;
  const torso = new Array(12);
  for (let i = 0; i < 12; i++) torso[i] = dv.getFloat64(112 + 8 * i, true);
  let deform;
  if (width === 4) {
    deform = new Float32Array(buffer.slice(offset + HEADER_BYTES, offset + HEADER_BYTES + 12 * v));
  } else {
    deform = new Float32Array(3 * v);
    for (let i = 0; i < 3 * v; i++) deform[i] = halfToFloat(dv.getUint16(HEADER_BYTES + 2 * i, true));
  }
  const at = offset + HEADER_BYTES + 3 * v * width;
  const samples = s ? new Int16Array(buffer.slice(at, at + 2 * s)) : null;
  return { index, deform, pose, torso, samples, bytes };
}
