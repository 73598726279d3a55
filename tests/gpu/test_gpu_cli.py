"""`pdgs-play SCENE.ply` rendering through the WGSL renderer: PNG from a camera, turntables, errors."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from pdgs.camera import save_camera
from pdgs.player.gpu.context import adapter_available
from pdgs.player.render_cli import main
from pdgs.ply import write_ply
from pdgs.png import png_bytes
from pdgs.scenes import head_camera, synthetic_head

needs_gpu = pytest.mark.skipif(not adapter_available(),
                               reason="no wgpu adapter (install mesa-vulkan-drivers)")


def _decode_png(data: bytes) -> np.ndarray:
    """Minimal decoder for the filter-0 RGB PNGs png_bytes writes."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h = int.from_bytes(body[:4], "big"), int.from_bytes(body[4:8], "big")
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    assert np.all(rows[:, 0] == 0)
    return rows[:, 1:].reshape(h, w, 3)


def test_png_encoding_round_trips():
    img = np.random.default_rng(0).integers(0, 256, (5, 7, 3)).astype(np.uint8)
    assert np.array_equal(_decode_png(png_bytes(img)), img)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("scene")
    write_ply(root / "head.ply", synthetic_head(1500))
    save_camera(root / "cam.json", head_camera(48, background=(0.2, 0.4, 0.6)))
    return root


@needs_gpu
def test_renders_a_png_from_a_camera(scene, capsys):
    from pdgs.player.gpu.renderer import render_cloud
    from pdgs.ply import read_ply

    out = scene / "frame.png"
    args = [str(scene / "head.ply"), "--camera", str(scene / "cam.json"), "--out", str(out), "--profile"]
    assert main(args) == 0
    img = _decode_png(out.read_bytes())
    expected = render_cloud(read_ply(scene / "head.ply"), head_camera(48, background=(0.2, 0.4, 0.6)))
    assert np.array_equal(img, np.clip(np.rint(expected * 255), 0, 255).astype(np.uint8))
    err = capsys.readouterr().err
    assert "rasterize" in err or "no timestamp" in err
    assert not [p for p in scene.iterdir() if p.name.startswith(".frame.png")]  # no temp left behind


@needs_gpu
def test_background_override(scene):
    out = scene / "white.png"
    assert main([str(scene / "head.ply"), "--camera", str(scene / "cam.json"), "--out", str(out),
                 "--background", "1,1,1"]) == 0
    from pdgs.player.gpu.renderer import render_cloud
    from pdgs.ply import read_ply

    expected = render_cloud(read_ply(scene / "head.ply"), head_camera(48, background=(1.0, 1.0, 1.0)))
    expected8 = np.clip(np.rint(expected * 255), 0, 255).astype(np.uint8)
    assert np.array_equal(_decode_png(out.read_bytes()), expected8)


@needs_gpu
def test_orbit_to_pngs_and_mp4(scene):
    frames = scene / "orbit"
    assert main([str(scene / "head.ply"), "--orbit", "3", "--size", "40x32", "--out", str(frames)]) == 0
    pngs = sorted(frames.glob("frame_*.png"))
    assert len(pngs) == 3 and _decode_png(pngs[0].read_bytes()).shape == (32, 40, 3)
    assert _decode_png(pngs[0].read_bytes()).max() > 50  # the head is in view
    mp4 = scene / "orbit.mp4"
    assert main([str(scene / "head.ply"), "--orbit", "4", "--size", "33x25", "--out", str(mp4)]) == 0
    assert mp4.stat().st_size > 100


@pytest.mark.parametrize("args, message", [
    (["missing.ply", "--camera", "cam.json"], "missing.ply"),
    (["head.ply"], "--camera"),
    (["head.ply", "--camera", "nope.json"], "nope.json"),
    (["head.ply", "--camera", "cam.json", "--background", "1,2"], "--background"),
    (["head.ply", "--orbit", "2", "--size", "big"], "--size"),
])
def test_errors_are_one_line_and_exit_2(scene, capsys, args, message):
    args = [str(scene / a) if a.endswith((".ply", ".json")) else a for a in args]
    assert main(args + ["--out", str(scene / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_no_adapter_is_one_clear_line(scene):
    import os
    import subprocess
    import sys

    argv = [str(scene / "head.ply"), "--orbit", "1", "--out", str(scene / "n.png")]
    code = f"from pdgs.player.render_cli import main; import sys; sys.exit(main({argv!r}))"
    env = {**os.environ, "WGPU_BACKEND_TYPE": "D3D12"}  # a backend this machine cannot have
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if proc.returncode == 0:
        pytest.skip("this machine has a D3D12 adapter")
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if "pdgs-play" in line]
    assert len(lines) == 1 and "no GPU adapter found" in lines[0] and "mesa-vulkan-drivers" in lines[0]
