// Loading an avatar over HTTP: avatar.json (the parts of bundle.json the renderer needs and the index
// of the arrays) and avatar.bin (the GPU-ready arrays), as player/web_assets.py writes them; every
// failure is a PageError with one readable line (a missing file, another format version, a bin that
// does not match its index).
import { PageError } from "./gpu.js";

const KIND = "pdgs-web-avatar", VERSION = 2;
const TYPES = { float32: Float32Array, uint32: Uint32Array, uint8: Uint8Array };

async function fetchOk(url, what) {
  let r;
  try {
    r = await fetch(url);
  } catch (e) {
    throw new PageError(`cannot load the avatar: ${what} could not be fetched (${e.message})`);
  }
  if (!r.ok) throw new PageError(`cannot load the avatar: ${what} is missing (HTTP ${r.status} for ${url})`);
  return r;
}

async function sha256Hex(buffer) {
  const digest = new Uint8Array(await crypto.subtle.digest("SHA-256", buffer));
  return Array.from(digest, (b) => b.toString(16).padStart(2, "0")).join("");
}

// -> { meta: avatar.json without its index, arrays: { name: TypedArray } }
export async function loadAvatar(url) {
  const r = await fetchOk(url, "avatar.json");
  let doc;
  try {
    doc = await r.json();
  } catch (e) {
    throw new PageError(`cannot load the avatar: ${url} is not JSON`);
  }
  if (doc.kind !== KIND) throw new PageError(`cannot load the avatar: ${url} is a ${doc.kind}, not a ${KIND}`);
  if (doc.version !== VERSION) {
    throw new PageError(`cannot load the avatar: ${url} has format version ${doc.version}; this page reads version ${VERSION}`);
  }
  const binUrl = new URL(doc.bin, new URL(url, location.href)).href;
  const blob = await (await fetchOk(binUrl, doc.bin)).arrayBuffer();
  if (blob.byteLength !== doc.bytes || (await sha256Hex(blob)) !== doc.sha256) {
    throw new PageError(`cannot load the avatar: ${doc.bin} has ${blob.byteLength} bytes, its size or sha256 differs from avatar.json`);
  }
  const arrays = {};
  for (const [name, e] of Object.entries(doc.arrays)) {
    const T = TYPES[e.dtype];
    const count = e.shape.reduce((x, y) => x * y, 1);
    if (!T || e.offset % 16 || e.offset + count * T.BYTES_PER_ELEMENT > blob.byteLength) {
      throw new PageError(`cannot load the avatar: ${name} in avatar.json does not fit ${doc.bin}`);
    }
    arrays[name] = new T(blob, e.offset, count);
  }
  for (const need of ["means", "scales_opacity", "quats", "sh", "camera"]) {
    if (!(need in arrays)) throw new PageError(`cannot load the avatar: avatar.json has no array ${need}`);
  }
  const meta = { ...doc };
  delete meta.arrays;
  return { meta, arrays };
}
