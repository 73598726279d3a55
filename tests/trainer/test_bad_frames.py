"""pdgs-train refuses a dataset whose frame (or person mask) file is truncated or missing, in one
line naming the file, before any training (trainer/prepare/integrity.py)."""

from __future__ import annotations

import shutil

import cv2
import numpy as np

from pdgs.trainer.cli import main
from pdgs.trainer.prepare.integrity import whole_image_problem


def test_whole_images_pass_and_cut_ones_do_not(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8)
    for ext in (".jpg", ".png"):
        ok, buf = cv2.imencode(ext, img)
        whole = tmp_path / f"a{ext}"
        whole.write_bytes(buf.tobytes())
        assert whole_image_problem(whole) is None
        cut = tmp_path / f"b{ext}"
        cut.write_bytes(buf.tobytes()[: len(buf) // 2])
        assert "truncated" in whole_image_problem(cut)
        assert cv2.imread(str(cut)) is not None or ext == ".png"  # OpenCV alone would take the cut JPEG
    assert whole_image_problem(tmp_path / "none.jpg") == "missing"


def test_train_refuses_a_truncated_or_missing_frame_in_one_line(obama, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(obama, bad)
    frame = bad / "frames" / "000010.jpg"
    frame.write_bytes(frame.read_bytes()[: frame.stat().st_size // 2])
    args = [str(bad), "--out", str(tmp_path / "run"), "--canonical-steps", "1", "--joint-steps", "0",
            "--quiet", "--no-compile"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(frame) in err[0] and "truncated" in err[0], err
    assert not (tmp_path / "run" / "checkpoint.pt").exists()
    frame.unlink()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(frame) in err[0] and "missing" in err[0], err
