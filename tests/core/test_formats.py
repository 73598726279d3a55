"""PLY and camera files: round trips, files from other tools' layouts, and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdgs.camera import Camera, load_camera, look_at, save_camera
from pdgs.errors import FormatError
from pdgs.ply import ply_bytes, read_ply, write_ply
from pdgs.scenes import random_cloud


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_ply_round_trip(tmp_path, degree):
    cloud = random_cloud(57, sh_degree=degree, seed=degree)
    write_ply(tmp_path / "a.ply", cloud)
    back = read_ply(tmp_path / "a.ply")
    for name in ("means", "log_scales", "quats", "opacity_raw", "sh"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cloud, name))
    assert back.sh_degree == degree


def test_ply_f_rest_is_channel_major(tmp_path):
    cloud = random_cloud(2, sh_degree=1, seed=0)
    cloud.sh[:, 1:] = 0
    cloud.sh[0, 1, 1] = 7.0  # first higher coefficient of the green channel
    data = ply_bytes(cloud)
    header, body = data.split(b"end_header\n")
    names = [line.split()[-1].decode() for line in header.splitlines() if line.startswith(b"property")]
    row = np.frombuffer(body, "<f4").reshape(2, len(names))[0]
    # f_rest_0..2 are R's three coefficients, f_rest_3..5 G's: G's first is f_rest_3.
    assert row[names.index("f_rest_3")] == 7.0 and row[names.index("f_rest_0")] == 0.0


def _header(props, n=1, fmt="binary_little_endian", extra=""):
    lines = ["ply", f"format {fmt} 1.0", f"element vertex {n}"] + [f"property float {p}" for p in props]
    return ("\n".join(lines) + "\n" + extra + "end_header\n").encode()


BASE = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
        "rot_0", "rot_1", "rot_2", "rot_3"]


def test_ply_from_another_tool_with_extra_properties_and_doubles(tmp_path):
    # Another writer: no normals, an extra property, big-endian doubles, a different order.
    props = ["opacity", "x", "y", "z", "segment_id", "f_dc_0", "f_dc_1", "f_dc_2",
             "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    header = ("ply\nformat binary_big_endian 1.0\ncomment other tool\nelement vertex 2\n"
              + "".join(f"property double {p}\n" for p in props) + "end_header\n").encode()
    values = np.arange(30, dtype=">f8").reshape(2, 15)
    (tmp_path / "b.ply").write_bytes(header + values.tobytes())
    cloud = read_ply(tmp_path / "b.ply")
    assert cloud.sh_degree == 0 and len(cloud) == 2
    np.testing.assert_array_equal(cloud.opacity_raw, [0, 15])
    np.testing.assert_array_equal(cloud.means[1], [16, 17, 18])


def test_ply_ascii(tmp_path):
    body = " ".join(str(float(i)) for i in range(len(BASE))) + "\n"
    (tmp_path / "c.ply").write_bytes(_header(BASE, fmt="ascii") + body.encode())
    assert read_ply(tmp_path / "c.ply").quats.tolist() == [[10.0, 11.0, 12.0, 13.0]]


@pytest.mark.parametrize("case,message", [
    ("missing", "lacks the 3DGS properties opacity"),
    ("truncated", "truncated"),
    ("faces", "single 'vertex' element"),
    ("not_ply", "not a PLY file"),
    ("rest", "not an SH degree"),
    ("absent", "cannot open"),
])
def test_ply_errors_are_one_clear_line(tmp_path, case, message):
    path = tmp_path / "bad.ply"
    if case == "missing":
        path.write_bytes(_header([p for p in BASE if p != "opacity"]) + bytes(4 * 13))
    elif case == "truncated":
        path.write_bytes(ply_bytes(random_cloud(10))[:-17])
    elif case == "faces":
        path.write_bytes(_header(BASE, extra="element face 1\nproperty list uchar int vertex_indices\n"))
    elif case == "not_ply":
        path.write_bytes(b"hello\n")
    elif case == "rest":
        path.write_bytes(_header(BASE + ["f_rest_0", "f_rest_1"]) + bytes(4 * 16))
    with pytest.raises(FormatError) as err:
        read_ply(path)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_camera_round_trip_and_defaults(tmp_path):
    cam = Camera(64, 48, 50.0, 55.0, 31.0, 25.5, look_at([1, 0, -3], [0, 0, 0]), (0.2, 0.3, 0.4))
    save_camera(tmp_path / "cam.json", cam)
    back = load_camera(tmp_path / "cam.json")
    assert back.to_dict() == cam.to_dict()
    d = cam.to_dict()
    del d["background"]
    (tmp_path / "nobg.json").write_text(json.dumps(d))
    assert load_camera(tmp_path / "nobg.json").background == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(cam.center, [1, 0, -3], atol=1e-12)


@pytest.mark.parametrize("mutate,message", [
    (lambda d: d.pop("fx"), "lacks the keys fx"),
    (lambda d: d.update(world_to_camera=[[1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "singular"),
    (lambda d: d.update(world_to_camera=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "4x4"),
    (lambda d: d.update(fy=-3), "positive"),
    (lambda d: d.update(focal=3), "unknown camera keys focal"),
])
def test_camera_errors(tmp_path, mutate, message):
    d = Camera(8, 8, 5.0, 5.0, 4.0, 4.0).to_dict()
    mutate(d)
    (tmp_path / "cam.json").write_text(json.dumps(d))
    with pytest.raises(FormatError) as err:
        load_camera(tmp_path / "cam.json")
    assert message in str(err.value)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(FormatError, match="not valid JSON"):
        load_camera(tmp_path / "broken.json")
