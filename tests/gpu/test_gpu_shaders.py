"""Every WGSL stage compiles into a pipeline, the host struct layouts match the WGSL structs, and
the player imports no torch."""

from __future__ import annotations

import re
import subprocess
import sys
from importlib import resources

import pytest

from pdgs.player.gpu import layouts, shaders
from pdgs.player.gpu.context import adapter_available

needs_gpu = pytest.mark.skipif(not adapter_available(),
                               reason="no wgpu adapter (install mesa-vulkan-drivers)")

# std430/uniform size and alignment of the scalar and vector types the structs may use.
_TYPES = {"u32": (4, 4), "f32": (4, 4), "vec2<u32>": (8, 8), "vec2<f32>": (8, 8),
          "vec4<u32>": (16, 16), "vec4<f32>": (16, 16)}


def _wgsl_structs(source: str) -> dict[str, list[tuple[str, str]]]:
    out = {}
    for name, body in re.findall(r"struct\s+(\w+)\s*\{([^}]*)\}", source):
        body = re.sub(r"//[^\n]*", "", body)
        out[name] = re.findall(r"(\w+)\s*:\s*([\w<>]+)", body)
    return out


def test_struct_layouts_match_the_numpy_dtypes():
    source = resources.files("pdgs.shaders").joinpath("common", "layout.wgsl").read_text()
    structs = _wgsl_structs(source)
    for name, dtype in layouts.STRUCTS.items():
        fields = structs[name]
        assert [f for f, _ in fields] == list(dtype.names), name
        offset, align = 0, 1
        for field, wgsl_type in fields:
            assert "vec3" not in wgsl_type, f"{name}.{field}: no vec3 in GPU structs"
            size, a = _TYPES[wgsl_type]
            offset = -(-offset // a) * a
            assert dtype.fields[field][1] == offset, f"{name}.{field} offset"
            assert dtype.fields[field][0].itemsize == size, f"{name}.{field} size"
            offset += size
            align = max(align, a)
        assert -(-offset // align) * align == dtype.itemsize, name


def test_host_constants_match_the_wgsl():
    source = shaders.common_source()
    for name in ("TILE_SIZE", "NO_SLOT", "SLOT_NUM_VISIBLE", "SLOT_NUM_INTERSECTIONS"):
        value = re.search(rf"const {name}: u32 = (\w+)u;", source).group(1)
        assert int(value, 0) == getattr(layouts, name), name
    splats_log2 = int(re.search(r"SPLATS_PER_ROW_LOG2: u32 = (\d+)u", source).group(1))
    assert 1 << splats_log2 == layouts.SPLATS_PER_ROW
    assert 1 << int(re.search(r"LIST_ROW_LOG2: u32 = (\d+)u", source).group(1)) == layouts.LIST_ROW


def test_stage_files_are_package_data():
    names = shaders.stage_names()
    for stage in ("project", "sort_count", "sort_scatter", "scan_reduce", "scan_top", "scan_add", "compact",
                  "gather", "emit_intersections", "tile_ranges", "rasterize"):
        assert stage in names
    for name in names:  # one compute entry point per file, named main
        assert len(re.findall(r"@compute", shaders.read_stage(name))) == 1, name
        assert "fn main(" in shaders.read_stage(name)


@needs_gpu
@pytest.mark.parametrize("stage", shaders.stage_names())
def test_every_stage_compiles_into_a_pipeline(stage):
    from pdgs.player.gpu.context import get_device

    k = shaders.Kernel(get_device(), stage)  # uncached: a fresh module and pipeline
    assert k.pipeline is not None and len(k.bindings) >= 2


@needs_gpu
def test_the_player_renders_without_importing_torch():
    code = (
        "import sys\n"
        "from pdgs.scenes import synthetic_head, head_camera\n"
        "from pdgs.player.gpu.renderer import render_cloud\n"
        "img = render_cloud(synthetic_head(200), head_camera(32))\n"
        "assert img.shape == (32, 32, 3)\n"
        "assert 'torch' not in sys.modules, 'the player imported torch'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
