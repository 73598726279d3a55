// The deform stage's per-frame HeadPose uniform from one frame's motion, in float64 as
// player/posing.py and player/gpu/deform.py compute it (head_pose_record), rounded to float32 at the end.
// Matrices are row-major arrays: pose [16] head -> camera, torso [12] ([A | s]), reference [16].

export function quatFromRotmat(m) {  // [9] row-major rotation -> [4] (w, x, y, z), w >= 0 (Shepperd)
  const xx = m[0], yy = m[4], zz = m[8];
  const a = m[7] - m[5], b = m[2] - m[6], c = m[3] - m[1];
  const d = m[1] + m[3], e = m[2] + m[6], f = m[5] + m[7];
  const diag = [1 + xx + yy + zz, 1 + xx - yy - zz, 1 - xx + yy - zz, 1 - xx - yy + zz];
  const cands = [[diag[0], a, b, c], [a, diag[1], d, e], [b, d, diag[2], f], [c, e, f, diag[3]]];
  let best = 0;
  for (let i = 1; i < 4; i++) if (diag[i] > diag[best]) best = i;  // the first maximum, as np.argmax
  const q = cands[best];
  const norm = Math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  const s = q[0] !== 0 ? Math.sign(q[0] / norm) : 1;
  return q.map((v) => (v / norm) * s);
}

function rotationOf(m4) { return [m4[0], m4[1], m4[2], m4[4], m4[5], m4[6], m4[8], m4[9], m4[10]]; }

// pose * reference^-1 (both head -> camera): the head's motion since the reference pose, [16].
export function headMotion(pose, ref) {
  const inv = new Array(16).fill(0);
  for (let i = 0; i < 3; i++) {
    for (let j = 0; j < 3; j++) inv[4 * i + j] = ref[4 * j + i];
    inv[4 * i + 3] = -(ref[i] * ref[3] + ref[4 + i] * ref[7] + ref[8 + i] * ref[11]);
  }
  inv[15] = 1;
  const out = new Array(16).fill(0);
  for (let i = 0; i < 4; i++) {
    for (let j = 0; j < 4; j++) {
      let sum = 0;
      for (let k = 0; k < 4; k++) sum += pose[4 * i + k] * inv[4 * k + j];
      out[4 * i + j] = sum;
    }
  }
  return out;
}

const IDENTITY_TORSO = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0];

// -> ArrayBuffer of the HeadPose struct (layout: shaders.json's structs.HeadPose).
export function headPoseRecord(layout, pose, reference, torso, numGaussians, numVertices) {
  const buf = new ArrayBuffer(layout.size);
  const f = new Float32Array(buf), u = new Uint32Array(buf);
  const at = (name) => layout.fields[name] / 4;
  const rel = reference ? headMotion(pose, reference) : [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
  const t = torso || IDENTITY_TORSO;
  for (let i = 0; i < 3; i++) {
    f.set(pose.slice(4 * i, 4 * i + 4), at(`rot_row${i}`));
    f.set(rel.slice(4 * i, 4 * i + 4), at(`rel_row${i}`));
    f.set(t.slice(4 * i, 4 * i + 4), at(`torso_row${i}`));
  }
  f.set(quatFromRotmat(rotationOf(pose)), at("quat"));
  f.set(quatFromRotmat(rotationOf(rel)), at("rel_quat"));
  u.set([numGaussians, numVertices, 0, 0], at("counts"));
  return buf;
}
