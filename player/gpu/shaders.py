"""Cached WGSL loading and compute kernels: a stage file with shaders/common/*.wgsl prepended,
its bind group layout derived from its own @binding declarations, one pipeline per constants."""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from importlib import resources

# Prepended to every stage, in this order (later files may use earlier ones).
COMMON_FILES = ("layout.wgsl", "math.wgsl", "sh.wgsl", "radix.wgsl")

# Uniform bindings with this name take a dynamic offset: one 256-byte record per dispatch.
DYNAMIC_UNIFORM = "params"

_BINDING = re.compile(
    r"@group\(0\)\s*@binding\((\d+)\)\s*var(?:<([^>]*)>)?\s+(\w+)\s*:\s*([^;]+);"
)


def stage_names() -> list[str]:
    """Every stage file (one compute entry point each), without the .wgsl suffix."""
    root = resources.files("pdgs.shaders")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".wgsl"))


@functools.cache
def read_stage(name: str) -> str:
    return resources.files("pdgs.shaders").joinpath(f"{name}.wgsl").read_text()


@functools.cache
def common_source() -> str:
    root = resources.files("pdgs.shaders").joinpath("common")
    return "\n".join(root.joinpath(f).read_text() for f in COMMON_FILES)


@functools.cache
def stage_source(name: str) -> str:
    """The complete WGSL of a stage: the common files, then the stage file."""
    return common_source() + "\n" + read_stage(name)


@dataclass(frozen=True)
class Binding:
    index: int
    name: str
    kind: str  # "uniform", "storage", "read-only-storage", "texture-float", "texture-uint"


def parse_bindings(source: str) -> list[Binding]:
    """The @group(0) bindings a stage declares, in binding order."""
    out = []
    for index, space, name, wgsl_type in _BINDING.findall(source):
        space = space.replace(" ", "")
        wgsl_type = wgsl_type.strip()
        if space == "uniform":
            kind = "uniform"
        elif space == "storage,read_write":
            kind = "storage"
        elif space in ("storage", "storage,read"):
            kind = "read-only-storage"
        elif wgsl_type.startswith("texture_2d<f32>"):
            kind = "texture-float"
        elif wgsl_type.startswith("texture_2d<u32>"):
            kind = "texture-uint"
        else:
            raise ValueError(f"unsupported binding {name}: var<{space}> {wgsl_type}")
        out.append(Binding(int(index), name, kind))
    return sorted(out, key=lambda b: b.index)


def _layout_entry(binding: Binding) -> dict:
    import wgpu

    entry = {"binding": binding.index, "visibility": wgpu.ShaderStage.COMPUTE}
    if binding.kind in ("uniform", "storage", "read-only-storage"):
        entry["buffer"] = {"type": binding.kind, "has_dynamic_offset": binding.name == DYNAMIC_UNIFORM}
    else:
        sample = "unfilterable-float" if binding.kind == "texture-float" else "uint"
        entry["texture"] = {"sample_type": sample, "view_dimension": "2d"}
    return entry


class Kernel:
    """One compute pipeline: a stage with fixed override constants, and its bind group layout."""

    def __init__(self, device, name: str, constants: dict[str, float | int | bool] | None = None):
        self.device = device
        self.name = name
        self.bindings = parse_bindings(read_stage(name))
        self.layout = device.create_bind_group_layout(entries=[_layout_entry(b) for b in self.bindings])
        module = _module(device, name)
        self.pipeline = device.create_compute_pipeline(
            label=name,
            layout=device.create_pipeline_layout(bind_group_layouts=[self.layout]),
            compute={"module": module, "entry_point": "main", "constants": dict(constants or {})},
        )
        self.dynamic = any(b.name == DYNAMIC_UNIFORM for b in self.bindings)

    def bind_group(self, **resources):
        """A bind group from resources named as in the WGSL (buffers or texture views)."""
        names = {b.name for b in self.bindings}
        if set(resources) != names:
            raise ValueError(f"{self.name}: bindings {sorted(names)}, given {sorted(resources)}")
        entries = []
        for b in self.bindings:
            res = resources[b.name]
            if b.kind.startswith("texture"):
                entries.append({"binding": b.index, "resource": res})
            elif b.name == DYNAMIC_UNIFORM:
                entries.append({"binding": b.index, "resource": {"buffer": res, "offset": 0, "size": 32}})
            else:
                whole = {"buffer": res, "offset": 0, "size": res.size}
                entries.append({"binding": b.index, "resource": whole})
        return self.device.create_bind_group(label=self.name, layout=self.layout, entries=entries)


_modules: dict[tuple[int, str], object] = {}
_kernels: dict[tuple, Kernel] = {}


def _module(device, name: str):
    key = (id(device), name)
    if key not in _modules:
        _modules[key] = device.create_shader_module(label=name, code=stage_source(name))
    return _modules[key]


def kernel(device, name: str, **constants) -> Kernel:
    """The cached kernel for (device, stage, constants): compiling costs ~0.1 s each on lavapipe."""
    key = (id(device), name, tuple(sorted(constants.items())))
    if key not in _kernels:
        _kernels[key] = Kernel(device, name, constants)
    return _kernels[key]
