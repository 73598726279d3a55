"""Outputs a user gets: written atomically with the user's ordinary permissions (the umask's, not
mkstemp's private 0600), one PNG writer that any decoder reads back exactly, one atomic folder."""

from __future__ import annotations

import os
import stat

import cv2
import numpy as np
import pytest

from pdgs.atomic import atomic_dir, atomic_path, atomic_write_text, current_umask
from pdgs.png import png_bytes, write_png


@pytest.fixture(params=[0o022, 0o027])
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_current_umask_reads_without_changing(umask):
    assert current_umask() == umask
    assert current_umask() == umask


def test_atomic_file_gets_ordinary_permissions(tmp_path, umask):
    atomic_write_text(tmp_path / "a.txt", "x")
    assert _mode(tmp_path / "a.txt") == 0o666 & ~umask  # 0644 under the usual 022
    with atomic_path(tmp_path / "b.bin") as tmp:
        assert _mode(tmp) == 0o666 & ~umask
        tmp.write_bytes(b"1")
    assert (tmp_path / "b.bin").read_bytes() == b"1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin"]  # no temporaries left


def test_atomic_dir_replaces_whole_and_cleans_up(tmp_path, umask):
    target = tmp_path / "out"
    with atomic_dir(target) as tmp:
        (tmp / "one").write_text("1")
    assert _mode(target) == 0o777 & ~umask and (target / "one").read_text() == "1"
    with atomic_dir(target) as tmp:
        (tmp / "two").write_text("2")
    assert sorted(p.name for p in target.iterdir()) == ["two"]  # replaced as a whole
    with pytest.raises(RuntimeError), atomic_dir(target) as tmp:
        (tmp / "three").write_text("3")
        raise RuntimeError("killed")
    assert sorted(p.name for p in target.iterdir()) == ["two"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary or old folder left


def test_mp4_gets_ordinary_permissions(tmp_path, umask):
    from pdgs.mp4 import Mp4Writer

    out = tmp_path / "v.mp4"
    with Mp4Writer(out, 16, 16, 25) as video:
        for i in range(3):
            video.write(np.full((16, 16, 3), i / 3, np.float32))
    assert out.stat().st_size > 0 and _mode(out) == 0o666 & ~umask


@pytest.mark.parametrize("shape", [(5, 7, 3), (6, 4)])
def test_png_round_trip(tmp_path, shape):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    write_png(tmp_path / "x.png", img)
    back = cv2.imread(str(tmp_path / "x.png"), cv2.IMREAD_UNCHANGED)
    expect = img[..., ::-1] if img.ndim == 3 else img  # cv2 reads BGR
    assert np.array_equal(back, expect)
    assert _mode(tmp_path / "x.png") == 0o666 & ~current_umask()


def test_png_floats_and_bad_shapes():
    f = np.array([[[0.0, 0.5, 1.0]]], np.float32)
    back = cv2.imdecode(np.frombuffer(png_bytes(f), np.uint8), cv2.IMREAD_UNCHANGED)
    assert back[0, 0].tolist() == [255, 128, 0]  # BGR of rint(255 * (0, 0.5, 1))
    with pytest.raises(ValueError):
        png_bytes(np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(ValueError):
        png_bytes(np.zeros((0, 4, 3), np.uint8))
