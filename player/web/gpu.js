// WebGPU device and compute kernels: one pipeline per (stage, override constants) from shaders.json,
// the stages composed by the installed package as player/gpu/shaders.py composes them for the Python
// player; per-dispatch parameter records; cached bind groups (player/gpu/encoding.py's twins).

export class PageError extends Error {}  // a readable one-line reason, shown in the page

export async function requestDevice() {
  if (!navigator.gpu) throw new PageError("this browser has no WebGPU (navigator.gpu is missing)");
  const adapter = await navigator.gpu.requestAdapter({ powerPreference: "high-performance" });
  if (!adapter) throw new PageError("WebGPU found no GPU adapter");
  const want = ["maxStorageBufferBindingSize", "maxBufferSize", "maxStorageBuffersPerShaderStage"];
  const requiredLimits = {};
  for (const k of want) requiredLimits[k] = adapter.limits[k];
  const device = await adapter.requestDevice({ requiredLimits });
  return { adapter, device };
}

export async function loadShaders(url) {
  const r = await fetch(url);
  if (!r.ok) throw new PageError(`cannot load the shaders: ${url} (HTTP ${r.status})`);
  const manifest = await r.json();
  if (manifest.kind !== "pdgs-shaders" || manifest.version !== 1) {
    throw new PageError(`${url}: shaders of kind ${manifest.kind} version ${manifest.version}; this page reads version 1`);
  }
  return manifest;
}

let nextId = 1;
const ids = new WeakMap();
function idOf(obj) {
  let id = ids.get(obj);
  if (id === undefined) { id = nextId++; ids.set(obj, id); }
  return id;
}

class Kernel {
  constructor(device, manifest, name, constants) {
    const stage = manifest.stages[name];
    if (!stage) throw new PageError(`shaders.json has no stage ${name}`);
    const dynamicName = manifest.constants.DYNAMIC_UNIFORM;
    this.name = name;
    this.bindings = stage.bindings;
    this.dynamicName = dynamicName;
    this.dynamic = stage.bindings.some((b) => b.name === dynamicName);
    const entries = stage.bindings.map((b) => {
      const e = { binding: b.index, visibility: GPUShaderStage.COMPUTE };
      if (b.kind === "uniform" || b.kind === "storage" || b.kind === "read-only-storage") {
        e.buffer = { type: b.kind, hasDynamicOffset: b.name === dynamicName };
      } else {
        e.texture = { sampleType: b.kind === "texture-float" ? "unfilterable-float" : "uint", viewDimension: "2d" };
      }
      return e;
    });
    this.layout = device.createBindGroupLayout({ label: name, entries });
    this.pipeline = device.createComputePipeline({
      label: name,
      layout: device.createPipelineLayout({ bindGroupLayouts: [this.layout] }),
      compute: { module: moduleOf(device, manifest, name), entryPoint: "main", constants },
    });
    this.device = device;
    this.id = idOf(this);
  }

  bindGroup(resources) {
    const entries = this.bindings.map((b) => {
      const res = resources[b.name];
      if (res === undefined) throw new Error(`${this.name}: no resource for binding ${b.name}`);
      if (b.kind.startsWith("texture")) return { binding: b.index, resource: res };
      if (b.name === this.dynamicName) return { binding: b.index, resource: { buffer: res, offset: 0, size: 32 } };
      return { binding: b.index, resource: { buffer: res, offset: 0, size: res.size } };
    });
    return this.device.createBindGroup({ label: this.name, layout: this.layout, entries });
  }
}

const modules = new WeakMap();  // device -> Map(stage -> GPUShaderModule)
function moduleOf(device, manifest, name) {
  if (!modules.has(device)) modules.set(device, new Map());
  const m = modules.get(device);
  if (!m.has(name)) m.set(name, device.createShaderModule({ label: name, code: manifest.stages[name].code }));
  return m.get(name);
}

export class Kernels {
  constructor(device, manifest) {
    this.device = device;
    this.manifest = manifest;
    this.cache = new Map();
  }

  // The cached kernel of a stage with these override constants (booleans as 0 / 1).
  get(name, constants = {}) {
    const c = {};
    for (const [k, v] of Object.entries(constants)) c[k] = Number(v);
    const key = name + JSON.stringify(Object.entries(c).sort());
    if (!this.cache.has(key)) this.cache.set(key, new Kernel(this.device, this.manifest, name, c));
    return this.cache.get(key);
  }
}

// PassParams records, one per dispatch at PARAMS_STRIDE bytes, uploaded once before each submit.
export class ParamsArena {
  constructor(device, manifest, capacity = 2048) {
    this.stride = manifest.constants.PARAMS_STRIDE;
    this.capacity = capacity;
    this.buffer = device.createBuffer({ label: "pass_params", size: capacity * this.stride,
                                        usage: GPUBufferUsage.UNIFORM | GPUBufferUsage.COPY_DST });
    this.records = new Uint32Array(capacity * this.stride / 4);
    this.fields = {};
    for (const [k, off] of Object.entries(manifest.structs.PassParams.fields)) this.fields[k] = off / 4;
    this.count = 0;
  }

  reset() { this.records.fill(0, 0, this.count * this.stride / 4); this.count = 0; }

  add(fields) {
    if (this.count >= this.capacity) throw new Error("too many dispatches in one frame for the parameter buffer");
    const base = this.count * this.stride / 4;
    for (const [k, v] of Object.entries(fields)) {
      if (!(k in this.fields)) throw new Error(`PassParams has no field ${k}`);
      this.records[base + this.fields[k]] = v >>> 0;
    }
    this.count += 1;
    return (this.count - 1) * this.stride;
  }

  upload(queue) {
    if (this.count) queue.writeBuffer(this.buffer, 0, this.records, 0, this.count * this.stride / 4);
  }
}

// Bind groups cached by kernel and resources; clear() after reallocating buffers.
export class BindGroups {
  constructor() { this.cache = new Map(); }

  get(kernel, resources) {
    const key = kernel.id + ":" + Object.keys(resources).sort().map((k) => `${k}=${idOf(resources[k])}`).join(",");
    let g = this.cache.get(key);
    if (!g) { g = kernel.bindGroup(resources); this.cache.set(key, g); }
    return g;
  }

  clear() { this.cache.clear(); }
}

const MAX_WORKGROUPS_X = 65535;

export function workgroups2d(count) {
  if (count <= MAX_WORKGROUPS_X) return [Math.max(count, 0), 1];
  const y = Math.ceil(count / MAX_WORKGROUPS_X);
  return [Math.ceil(count / y), y];
}

// Set the pipeline and bind group, then dispatch (`workgroups` linear, or an [x, y] pair).
export function runKernel(pass, binds, kernel, workgroups, offset, resources) {
  pass.setPipeline(kernel.pipeline);
  const group = binds.get(kernel, resources);
  if (kernel.dynamic) pass.setBindGroup(0, group, [offset]);
  else pass.setBindGroup(0, group);
  const [x, y] = Array.isArray(workgroups) ? workgroups : workgroups2d(workgroups);
  if (x > 0 && y > 0) pass.dispatchWorkgroups(x, y, 1);
}
