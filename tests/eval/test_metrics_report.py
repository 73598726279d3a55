"""Report files, the side-by-side video, the gate plot, and that none of pdgs.eval.metrics imports torch."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import wave

import cv2
import imageio_ffmpeg
import numpy as np
import pytest

from pdgs.errors import PdgsError
from pdgs.eval.metrics.gate_plot import plot_gate
from pdgs.eval.metrics.quality import lpips_not_computed_reason, syncnet_not_computed
from pdgs.eval.metrics.report import read_metrics, side_by_side, side_by_side_writer, write_report
from pdgs.eval.metrics.result import NotComputed, format_metric


def _metrics(psnr=33.5):
    return {"psnr_full": psnr, "psnr_face": 30.1, "ssim_full": 0.97, "lpips": NotComputed(
        lpips_not_computed_reason()), "lmd_mediapipe": 2.66, "sync_conf": syncnet_not_computed(),
        "frames": 200, "my_metric": 1.25}


def test_report_files_exist_and_parse(tmp_path):
    compare = {"gated LFM": _metrics(), "concat": _metrics(33.1), "audio only": {"psnr_full": math.inf}}
    jp, mp = write_report(tmp_path, _metrics(), compare)
    doc = json.loads(jp.read_text())
    assert doc["metrics"]["psnr_full"] == 33.5
    assert doc["metrics"]["lpips"] == {"not_computed": "LPIPS needs AlexNet weights (give --lpips-weights)"}
    assert doc["compare"]["audio only"]["psnr_full"] == "inf"  # strict JSON has no Infinity
    metrics, cmp = read_metrics(jp)
    assert metrics == _metrics() and cmp["audio only"]["psnr_full"] == math.inf

    md = mp.read_text()
    assert "PSNR full frame (dB)" in md and "PSNR face crop (dB)" in md
    assert "not computed (LPIPS needs AlexNet weights (give --lpips-weights))" in md
    assert "| my_metric | 1.2500 |" in md
    main, comparison = md.split("## Comparison")
    rows = [ln for ln in main.splitlines() if ln.startswith("| ")]
    assert len(rows) == 1 + len(_metrics())  # header + one row per metric
    crow = [ln for ln in comparison.splitlines() if ln.startswith("|")]
    assert "| not computed [1] |" in comparison and "[1] not computed: LPIPS needs" in comparison
    assert len(crow) == 2 + 3  # header, rule, one row per avatar
    ncols = crow[0].count(" | ") + 1
    assert all(r.replace("\\|", "").count("|") == ncols + 1 for r in crow)
    assert crow[-1].startswith("| audio only | inf | - |")
    assert not list(tmp_path.glob(".*"))  # no temporary files left


def test_report_without_compare(tmp_path):
    _, mp = write_report(tmp_path, {"psnr_full": 20.0, "x": NotComputed("a | b")})
    md = mp.read_text()
    assert "Comparison" not in md and "not computed (a \\| b)" in md
    assert "compare" not in json.loads((tmp_path / "metrics.json").read_text())


def test_format_metric():
    assert format_metric(33.456789) == "33.4568"
    assert format_metric(math.inf) == "inf"
    assert format_metric(7) == "7"
    assert str(NotComputed("not computed: x")) == "not computed (x)"


def _wav(path, seconds=1.0, sr=16000):
    t = np.arange(int(seconds * sr)) / sr
    data = (0.3 * np.sin(2 * np.pi * 440 * t) * 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(data.tobytes())
    return path


def _streams(path) -> str:
    r = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                       capture_output=True, text=True)
    return r.stderr


def _pair(i, h=36, w=42):
    real = np.full((h, w, 3), 100, np.uint8)
    rendered = real.copy()
    rendered[:, : w // 2] = 100 + i  # error grows with the frame index
    return real, rendered


def test_side_by_side_frame():
    real, rendered = _pair(10)
    f = side_by_side(real, rendered)
    assert f.shape == (36, 126, 3)
    assert (f[:, 84:105] == 40).all() and (f[:, 105:] == 0).all()  # |10| x 4
    assert side_by_side(real, np.full_like(real, 0))[0, -1, 0] == 255  # clipped
    with pytest.raises(ValueError):
        side_by_side(real, rendered[:, :10])


def test_side_by_side_video_frames_and_audio(tmp_path):
    out = tmp_path / "sbs.mp4"
    with side_by_side_writer(out, 25, audio_path=_wav(tmp_path / "a.wav")) as w:
        for i in range(12):
            w.write(*_pair(i))
    assert w.frames == 12
    n, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert n == 12
    info = _streams(out)
    assert "Audio:" in info and "Video: h264" in info
    cap = cv2.VideoCapture(str(out))
    ok, bgr = cap.read()
    cap.release()
    assert ok and bgr.shape == (36, 126, 3)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_side_by_side_video_odd_size_no_audio(tmp_path):
    out = tmp_path / "odd.mp4"
    with side_by_side_writer(out, 30) as w:
        for i in range(5):
            w.write(*_pair(i, 21, 33))
    assert imageio_ffmpeg.count_frames_and_secs(str(out))[0] == 5
    assert "Audio:" not in _streams(out)


def test_side_by_side_error_leaves_no_file(tmp_path):
    out = tmp_path / "bad.mp4"
    with pytest.raises(ValueError), side_by_side_writer(out, 25) as w:
        w.write(*_pair(0))
        w.write(*_pair(1, 20, 20))  # size change
    assert not list(tmp_path.iterdir())
    with pytest.raises(PdgsError):
        side_by_side_writer(out, 25, audio_path=tmp_path / "missing.wav")


def test_gate_plot_png(tmp_path):
    intervals = [(0.0, 0.3, "SIL"), (0.3, 0.4, "M"), (0.4, 0.55, "AY1"), (0.55, 0.62, "N"), (0.62, 0.7, "p"),
                 (0.7, 0.9, "IY"), (0.9, 0.95, "B"), (0.95, 1.4, "sil")]
    times = np.arange(0, 1.4, 0.04)
    gate = 0.4 + 0.1 * np.sin(times * 7)
    out = tmp_path / "gate.png"
    plot_gate(times, gate, intervals, out, "test")
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > 600
    # bilabial boxes are red: some strongly red pixels exist
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert ((r > 180) & (g < 80) & (b < 80)).sum() > 500
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    with pytest.raises(ValueError):
        plot_gate(times, gate[:-1], intervals, out, "bad")


def test_metrics_never_import_torch():
    code = ("import sys, numpy as np\n"
            "import pdgs.eval.metrics, pdgs.eval.metrics.image, pdgs.eval.metrics.landmarks\n"
            "import pdgs.eval.metrics.articulation, pdgs.eval.metrics.quality, pdgs.eval.metrics.niqe\n"
            "import pdgs.eval.metrics.gate_plot, pdgs.eval.metrics.report\n"
            "from pdgs.eval.metrics.landmarks import MediapipeLips\n"
            "MediapipeLips(video=False).track([np.zeros((64, 64, 3), np.uint8)])\n"
            "from pdgs.eval.metrics.quality import brisque\n"
            "brisque(np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8))\n"
            "assert 'torch' not in sys.modules, 'torch imported'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
