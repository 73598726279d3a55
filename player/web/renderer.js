// The browser's Gaussian splatting renderer: player/gpu/renderer.py's passes (deform, project, compact,
// depth sort, gather, emit, tile sort, tile ranges, rasterize) and then composite over the plate, in one
// command encoder and submit, with the same stage shaders, constants and buffer sizes; the 8-bit frame
// lands in `pixels` and, when a canvas is attached, on the canvas. Id spaces: shaders/common/layout.wgsl.
import { BindGroups, Kernels, PageError, ParamsArena, runKernel } from "./gpu.js";
import { headPoseRecord } from "./posing.js";
import { PrefixScan, RadixSort } from "./sort.js";

const U = () => GPUBufferUsage;
const rows = (count, perRow) => Math.max(1, Math.ceil(count / perRow));
const bitLength = (x) => (x === 0 ? 0 : 32 - Math.clz32(x));

export class Renderer {
  // avatar: avatar.js's loadAvatar() result; shaders: shaders.json.
  constructor(device, shaders, avatar) {
    this.device = device;
    this.c = shaders.constants;
    this.structs = shaders.structs;
    this.kernels = new Kernels(device, shaders);
    this.arena = new ParamsArena(device, shaders);
    this.binds = new BindGroups();
    this.scan = new PrefixScan(this.kernels, this.c.SCAN_WORKGROUP, this.c.SCAN_ITEMS);
    this.depthSort = new RadixSort(this.kernels, true, this.c.SORT_WORKGROUP, this.c.SORT_ITEMS, this.scan);
    this.buffers = {};
    this.sizes = {};
    this.textures = {};
    this.capacity = 0;
    this.bound = 0;
    this.lastStats = null;
    this.canvas = null;
    const m = avatar.meta, a = avatar.arrays;
    this.width = m.width;
    this.height = m.height;
    this.n = m.num_gaussians;
    this.v = m.num_vertices || 0;
    this.shDegree = m.sh_degree;
    this.reference = m.reference_pose ? m.reference_pose.flat() : null;
    this.camera = this.uniform("camera", 256, a.camera);
    this.setScene(a);
    this.deforms = "canonical_means" in a;
    if (this.deforms) this.setDeformer(a);
    this.setPlate(a.plate);
  }

  // -- buffers -------------------------------------------------------------------------------

  buffer(name, size, usage) {
    size = Math.max(16, Math.ceil(size / 16) * 16);
    if ((this.sizes[name] ?? -1) < size) {
      if (this.buffers[name]) this.buffers[name].destroy();
      this.buffers[name] = this.device.createBuffer({ label: name, size,
        usage: usage ?? (U().STORAGE | U().COPY_SRC | U().COPY_DST) });
      this.sizes[name] = size;
      this.binds.clear();
    }
    return this.buffers[name];
  }

  upload(name, data, usage) {
    const buf = this.buffer(name, data.byteLength, usage);
    if (data.byteLength) this.device.queue.writeBuffer(buf, 0, data);
    return buf;
  }

  uniform(name, size, data) {
    const buf = this.device.createBuffer({ label: name, size, usage: U().UNIFORM | U().COPY_DST });
    if (data) this.device.queue.writeBuffer(buf, 0, data);
    return buf;
  }

  texture(name, width, texRows, format) {
    const have = this.textures[name];
    if (!have || have.rows < texRows) {
      if (have) have.texture.destroy();
      const texture = this.device.createTexture({ label: name, size: [width, texRows, 1], format,
        usage: GPUTextureUsage.TEXTURE_BINDING | GPUTextureUsage.COPY_DST });
      this.textures[name] = { texture, rows: texRows, view: texture.createView() };
      this.binds.clear();
    }
    return this.textures[name];
  }

  setScene(a) {
    const n = this.n, c = this.c;
    if (rows(n, c.SPLATS_PER_ROW) > c.MAX_TEXTURE_ROWS) throw new PageError(`${n} Gaussians exceed this GPU's limits`);
    for (const name of ["means", "scales_opacity", "quats", "sh"]) this.upload(name, a[name]);
    this.buffer("projected", n * this.structs.Projected.size);
    for (const name of ["visible_flags", "tile_counts", "depth_keys", "depth_keys_tmp", "gaussian_ids",
                        "gaussian_ids_tmp", "intersection_offsets"]) this.buffer(name, 4 * n);
    const r = rows(n, c.SPLATS_PER_ROW);
    this.buffer("splats", r * c.SPLATS_PER_ROW * 3 * 16);
    this.texture("splat_tex", 3 * c.SPLATS_PER_ROW, r, "rgba32float");
    this.buffer("counters", 4 * c.NUM_COUNTERS);
    if (this.capacity === 0) this.grow(Math.max(8 * n, 1 << 16));
    this.bound = this.capacity;
  }

  grow(wanted) {
    const c = this.c;
    const capacity = rows(wanted, c.LIST_ROW) * c.LIST_ROW;
    if (capacity * 4 > this.device.limits.maxStorageBufferBindingSize || capacity / c.LIST_ROW > c.MAX_TEXTURE_ROWS) {
      throw new PageError(`${wanted} tile intersections exceed this GPU's buffer limits`);
    }
    this.capacity = capacity;
    this.bound = capacity;
    for (const name of ["isect_keys", "isect_keys_tmp", "isect_values", "isect_values_tmp"]) this.buffer(name, 4 * capacity);
    this.texture("list_tex", c.LIST_ROW, capacity / c.LIST_ROW, "r32uint");
  }

  setDeformer(a) {
    this.upload("canonical_means", a.canonical_means);
    this.upload("canonical_quats", a.canonical_quats);
    this.upload("gaussian_bindings", a.bindings);
    this.offsetsHost = new Float32Array(Math.max(1, this.v) * 4);
    this.upload("vertex_offsets", this.offsetsHost);
    this.pose = this.uniform("head_pose", this.structs.HeadPose.size);
    this.setFrame(null, this.reference, null);
  }

  // plate: [H, W, 3] uint8 -> the float32 values numpy's astype(float32) / 255 gives (fround of the
  // double quotient is the correctly rounded float32 quotient).
  setPlate(plate) {
    const px = this.width * this.height, out = new Float32Array(4 * px);
    if (plate) for (let p = 0; p < px; p++) for (let k = 0; k < 3; k++) out[4 * p + k] = Math.fround(plate[3 * p + k] / 255);
    this.upload("plate", out);
    this.rowStride = Math.ceil(this.width / 64) * 64;
    this.buffer("pixels", 4 * this.rowStride * this.height);
  }

  // One frame's motion: deform [V * 3] float32 (null: none), pose [16] head -> camera, torso [12] [A | s] (null: identity).
  setFrame(deform, pose, torso) {
    if (!this.deforms) return;
    const h = this.offsetsHost;
    h.fill(0);
    if (deform) {
      if (deform.length !== 3 * this.v) throw new PageError(`a frame's deformation has ${deform.length / 3} vertices, the avatar ${this.v}`);
      for (let i = 0; i < this.v; i++) { h[4 * i] = deform[3 * i]; h[4 * i + 1] = deform[3 * i + 1]; h[4 * i + 2] = deform[3 * i + 2]; }
    }
    const q = this.device.queue;
    if (this.v) q.writeBuffer(this.buffers.vertex_offsets, 0, h);
    q.writeBuffer(this.pose, 0, headPoseRecord(this.structs.HeadPose, pose, this.reference, torso, this.n, this.v));
  }

  // The frame goes to a 2D canvas through a readback of `pixels`: a WebGPU canvas context takes the GPU
  // process down in headless chromium on SwiftShader (docs/player.md, design notes).
  attachCanvas(canvas) {
    canvas.width = this.width;
    canvas.height = this.height;
    this.canvas = canvas.getContext("2d");
    this.imageData = this.canvas.createImageData(this.width, this.height);
  }

  // -- frame ---------------------------------------------------------------------------------

  // Render the frame set by setFrame; resolves once the GPU is done: {visible, intersections, renders}.
  async render() {
    const c = this.c;
    const tilesX = Math.ceil(this.width / c.TILE_SIZE), tilesY = Math.ceil(this.height / c.TILE_SIZE);
    if (tilesX * tilesY > c.MAX_TILES) throw new PageError(`${this.width}x${this.height} has too many tiles`);
    let renders = 0, counters;
    for (;;) {
      renders += 1;
      counters = await this.renderOnce(tilesX, tilesY);
      const wanted = counters[c.SLOT_NUM_INTERSECTIONS];
      const fits = wanted <= this.bound;
      if (wanted > this.capacity) this.grow(Math.trunc(wanted * c.BOUND_MARGIN));
      this.bound = Math.min(this.capacity, rows(Math.trunc(wanted * c.BOUND_MARGIN), c.LIST_ROW) * c.LIST_ROW);
      if (fits) break;
    }
    if (this.canvas) await this.present();
    this.lastStats = { visible: counters[c.SLOT_NUM_VISIBLE], intersections: counters[c.SLOT_NUM_INTERSECTIONS], renders };
    return this.lastStats;
  }

  async present() {
    this.imageData.data.set(await this.readPixels());
    this.canvas.putImageData(this.imageData, 0, 0);
  }

  // The last frame's pixels: [H * W * 4] RGBA8 (the canvas's, and for tests and thumbnails).
  async readPixels() {
    const bytes = 4 * this.rowStride * this.height;
    const staging = this.buffer("pixels_readback", bytes, U().MAP_READ | U().COPY_DST);
    const enc = this.device.createCommandEncoder();
    enc.copyBufferToBuffer(this.buffers.pixels, 0, staging, 0, bytes);
    this.device.queue.submit([enc.finish()]);
    await staging.mapAsync(GPUMapMode.READ, 0, bytes);
    const padded = new Uint8Array(staging.getMappedRange(0, bytes));
    const out = new Uint8Array(4 * this.width * this.height);
    const row = 4 * this.width;
    for (let y = 0; y < this.height; y++) out.set(padded.subarray(4 * this.rowStride * y, 4 * this.rowStride * y + row), row * y);
    staging.unmap();
    return out;
  }

  async renderOnce(tilesX, tilesY) {
    const c = this.c, dev = this.device, n = this.n, b = this.buffers;
    const numTiles = tilesX * tilesY, width = this.width, height = this.height;
    const tileBits = Math.max(1, bitLength(numTiles));  // room for the sentinel id numTiles
    const sortedBits = 32 - tileBits;
    const packed = n <= 2 ** sortedBits;
    const tilePasses = Math.ceil(tileBits / 4);
    const cap = this.bound;
    const W = c.WORKGROUP;

    const histLen = Math.max(this.depthSort.histogramBytes(n), 4 * 16 * Math.ceil(cap / this.depthSort.block));
    const histogram = this.buffer("histogram", histLen);
    const blockSums = this.buffer("block_sums", this.scan.blockSumsBytes(Math.max(histLen / 4, n)));
    const tileRanges = this.buffer("tile_ranges", 8 * numTiles);
    const state = this.buffer("pixel_state", 16 * width * height);
    const image = this.buffer("image", 16 * width * height);
    const readback = this.buffer("counters_readback", 16, U().MAP_READ | U().COPY_DST);
    const splatTex = this.textures.splat_tex, listTex = this.textures.list_tex;
    const counters = b.counters;
    const tileSort = new RadixSort(this.kernels, !packed, c.SORT_WORKGROUP, c.SORT_ITEMS, this.scan);
    const k = this.kernels;
    const kProject = k.get("project", { WORKGROUP: W, SH_DEGREE: this.shDegree });
    const kCompact = k.get("compact", { WORKGROUP: W });
    const kGather = k.get("gather", { WORKGROUP: W });
    const kEmit = k.get("emit_intersections", { WORKGROUP: W, PACKED: packed, SORTED_BITS: sortedBits });
    const kRanges = k.get("tile_ranges", { WORKGROUP: W, TILE_SHIFT: packed ? sortedBits : 0 });
    const kRaster = k.get("rasterize", { SEGMENT: c.RASTER_SEGMENT, STRIPS: c.RASTER_STRIPS,
                                         LIST_MASK: packed ? (2 ** sortedBits) - 1 : 0xFFFFFFFF });
    const kComposite = k.get("composite", { WORKGROUP: W, ROW_STRIDE: this.rowStride });
    const arena = this.arena, binds = this.binds, cam = this.camera, P = arena.buffer;
    arena.reset();
    const groups = Math.ceil(n / W);
    const enc = dev.createCommandEncoder();
    let cp;

    if (this.deforms) {
      cp = enc.beginComputePass({ label: "deform" });
      runKernel(cp, binds, k.get("deform", { WORKGROUP: W }), groups, 0, {
        pose: this.pose, canonical_means: b.canonical_means, canonical_quats: b.canonical_quats,
        bindings: b.gaussian_bindings, vertex_offsets: b.vertex_offsets, means: b.means, quats: b.quats });
      cp.end();
    }

    cp = enc.beginComputePass({ label: "project" });
    runKernel(cp, binds, kProject, groups, 0, { camera: cam, means: b.means, scales_opacity: b.scales_opacity,
      quats: b.quats, sh: b.sh, projected: b.projected, visible_flags: b.visible_flags, tile_counts: b.tile_counts });
    cp.end();

    cp = enc.beginComputePass({ label: "compact" });
    this.scan.encode(cp, arena, binds, b.visible_flags, blockSums, counters, n, c.SLOT_NUM_VISIBLE);
    let off = arena.add({ length: n });
    runKernel(cp, binds, kCompact, groups, off, { params: P, projected: b.projected,
      visible_from_gaussian: b.visible_flags, depth_keys: b.depth_keys, gaussian_from_visible: b.gaussian_ids });
    cp.end();

    cp = enc.beginComputePass({ label: "depth_sort" });
    const [, gaussianFromSorted] = this.depthSort.encode(cp, arena, binds, {
      keys: b.depth_keys, values: b.gaussian_ids, keysTmp: b.depth_keys_tmp, valuesTmp: b.gaussian_ids_tmp,
      histogram, blockSums, counters, length: n, countSlot: c.SLOT_NUM_VISIBLE, passes: 8 });
    cp.end();

    cp = enc.beginComputePass({ label: "gather" });
    runKernel(cp, binds, kGather, groups, off, { params: P, counters, gaussian_from_sorted: gaussianFromSorted,
      projected: b.projected, tile_counts: b.tile_counts, splats: b.splats, intersection_offsets: b.intersection_offsets });
    this.scan.encode(cp, arena, binds, b.intersection_offsets, blockSums, counters, n, c.SLOT_NUM_INTERSECTIONS);
    cp.end();
    enc.copyBufferToTexture({ buffer: b.splats, bytesPerRow: 3 * c.SPLATS_PER_ROW * 16, rowsPerImage: splatTex.rows },
                            { texture: splatTex.texture }, [3 * c.SPLATS_PER_ROW, splatTex.rows, 1]);

    cp = enc.beginComputePass({ label: "emit" });
    off = arena.add({ length: n, capacity: cap });
    runKernel(cp, binds, kEmit, groups, off, { camera: cam, params: P, counters, splat_tex: splatTex.view,
      intersection_offsets: b.intersection_offsets, keys: b.isect_keys, values: b.isect_values });
    cp.end();

    cp = enc.beginComputePass({ label: "tile_sort" });
    const [keys, values] = tileSort.encode(cp, arena, binds, {
      keys: b.isect_keys, values: b.isect_values, keysTmp: b.isect_keys_tmp, valuesTmp: b.isect_values_tmp,
      histogram, blockSums, counters, length: cap, countSlot: c.SLOT_NUM_INTERSECTIONS,
      shift: packed ? sortedBits : 0, passes: tilePasses });
    cp.end();
    const listRows = rows(cap, c.LIST_ROW);
    enc.copyBufferToTexture({ buffer: packed ? keys : values, bytesPerRow: c.LIST_ROW * 4, rowsPerImage: listRows },
                            { texture: listTex.texture }, [c.LIST_ROW, listRows, 1]);
    enc.clearBuffer(tileRanges);

    cp = enc.beginComputePass({ label: "tile_ranges" });
    off = arena.add({ length: cap });
    runKernel(cp, binds, kRanges, Math.ceil(cap / W), off, { camera: cam, params: P, counters, keys, tile_ranges: tileRanges });
    cp.end();

    cp = enc.beginComputePass({ label: "rasterize" });
    for (let segment = 0; segment < Math.max(1, Math.ceil(n / c.RASTER_SEGMENT)); segment++) {
      off = arena.add({ segment });
      runKernel(cp, binds, kRaster, [tilesX, tilesY], off, { camera: cam, params: P, tile_ranges: tileRanges,
        sorted_from_intersection: listTex.view, splat_tex: splatTex.view, state, image });
    }
    cp.end();

    cp = enc.beginComputePass({ label: "composite" });
    runKernel(cp, binds, kComposite, Math.ceil((width * height) / W), 0, { camera: cam, image, plate: b.plate,
      pixels: b.pixels });
    cp.end();

    enc.copyBufferToBuffer(counters, 0, readback, 0, 16);
    arena.upload(dev.queue);
    dev.queue.submit([enc.finish()]);
    await readback.mapAsync(GPUMapMode.READ);
    const out = new Uint32Array(readback.getMappedRange().slice(0));
    readback.unmap();
    return out;
  }
}
