"""The browser player's formats round-trip: the binary motion frame, the web avatar (avatar.json +
avatar.bin), the composed shaders (shaders.json) against the installed package."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdgs.errors import FormatError
from pdgs.player import motion_frames, web_assets


def test_a_motion_frame_round_trips():
    rng = np.random.default_rng(0)
    deform = rng.normal(0, 0.01, (478, 3)).astype(np.float32)
    pose = np.eye(4)
    pose[:3] = rng.normal(size=(3, 4))
    torso = rng.normal(size=(3, 4))
    samples = rng.uniform(-1, 1, 640).astype(np.float32)
    data = motion_frames.encode(7, deform, pose, torso, samples)
    assert len(data) == motion_frames.frame_bytes(478, samples=640) == 208 + 478 * 12 + 1280
    f = motion_frames.decode(data)
    assert f.index == 7 and np.array_equal(f.deform, deform) and np.array_equal(f.pose, pose)
    assert np.array_equal(f.torso, torso)
    assert np.array_equal(f.samples, (samples * 32767).astype(np.int16))
    half = motion_frames.decode(motion_frames.encode(7, deform, pose, torso, None, motion_frames.FLOAT16))
    assert half.samples is None and np.abs(half.deform - deform).max() < 1e-5
    assert len(motion_frames.encode(0, None, pose, num_vertices=478)) == 208 + 478 * 12


@pytest.mark.parametrize("damage, message", [
    (lambda d: d[:100], "at least 208 bytes"),
    (lambda d: b"JUNK" + d[4:], "not a motion frame"),
    (lambda d: d + b"\0\0", "its header says"),
    (lambda d: d[:10] + b"\x09" + d[11:], "unknown deformation encoding 9"),
])
def test_a_damaged_motion_frame_is_refused_in_one_line(damage, message):
    data = motion_frames.encode(3, np.zeros((10, 3), np.float32), np.eye(4))
    with pytest.raises(FormatError, match=message):
        motion_frames.decode(damage(data))


def test_a_web_avatar_round_trips_and_refuses_another_version():
    arrays = {"means": np.arange(12, dtype=np.float32).reshape(3, 4), "bindings": np.arange(7, dtype=np.uint32),
              "plate": np.arange(5, dtype=np.uint8)}
    doc, blob = web_assets.encode_avatar({"name": "x", "width": 2}, arrays)
    meta, back = web_assets.decode_avatar(doc, blob)
    assert meta["name"] == "x" and meta["kind"] == web_assets.WEB_AVATAR_KIND
    for k, a in arrays.items():
        assert back[k].dtype == a.dtype and np.array_equal(back[k], a)
        assert json.loads(doc)["arrays"][k]["offset"] % 16 == 0
    other = json.loads(doc)
    other["version"] = web_assets.WEB_AVATAR_VERSION - 1
    with pytest.raises(FormatError, match="version"):
        web_assets.decode_avatar(json.dumps(other).encode(), blob)
    with pytest.raises(FormatError, match="sha256"):
        web_assets.decode_avatar(doc, blob[:-1] + b"\1")


def test_the_shaders_are_composed_from_the_installed_package():
    from pdgs.player.gpu import shaders

    manifest = web_assets.shader_manifest()
    assert set(manifest["stages"]) == set(shaders.stage_names()) >= {"deform", "project", "rasterize", "composite"}
    for name, stage in manifest["stages"].items():
        assert stage["code"] == shaders.stage_source(name)
        parsed = shaders.parse_bindings(shaders.read_stage(name))
        assert [b["name"] for b in stage["bindings"]] == [b.name for b in parsed]
    assert manifest["structs"]["HeadPose"]["size"] == 192
    for name in (*web_assets.SCRIPT_FILES, "static.html", "static.js", "live.js", "index.html"):
        assert web_assets.script_bytes(name)  # package data: pip install ships the browser player


def test_the_browser_pose_record_matches_the_python_one():
    """posing.js is checked in chromium through the pixels; here its reference, head_pose_record, is
    pinned to the layout the page reads from shaders.json."""
    from pdgs.player.gpu.deform import head_pose_record
    from pdgs.player.gpu.layouts import HEAD_POSE_DTYPE

    fields = web_assets.shader_manifest()["structs"]["HeadPose"]["fields"]
    assert fields == {f: HEAD_POSE_DTYPE.fields[f][1] for f in HEAD_POSE_DTYPE.names}
    rec = head_pose_record(np.eye(4), 5, 3)
    assert rec["counts"].tolist() == [5, 3, 0, 0]
