"""Faults on a real Ray cluster of this machine (issue 47): a head and a worker node; the worker node
is SIGKILLed while it trains, and its replacement while it renders. The batch completes: the training
was retried and resumed from its checkpoint to the same final checkpoint as an uninterrupted
pdgs-train, and the killed render left no partial mp4 (the retry wrote a whole one)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import torch
from killing import assert_same_state
from ray_env import need_ray_on_loopback, run_on_loopback

from media import SPEECH

HERE = Path(__file__).resolve().parent
TRAIN_ARGS = ["--resolution", "64", "--canonical-steps", "4", "--joint-steps", "4", "--checkpoint-every", "1",
              "--no-compile", "--quiet"]


def test_killed_worker_nodes_lose_nothing(obama, tmp_path):
    need_ray_on_loopback()
    manifest = tmp_path / "faults.toml"
    manifest.write_text(f"""version = 1
[[train]]
id = "avatar"
dataset = "{obama}"
args = {json.dumps(TRAIN_ARGS)}

[[export]]
id = "bundle"
run = "avatar"

[[play]]
id = "peter"
bundle = "bundle"
audio = "{SPEECH / 'mother.flac'}"
transcript = "{SPEECH / 'mother.txt'}"
""")
    out = tmp_path / "out"
    result = tmp_path / "result.json"
    res = run_on_loopback([str(HERE / "fault_scenario.py"), str(manifest), str(out), str(result)], timeout=1200)
    stderr = (tmp_path / "batch.stderr").read_text() if (tmp_path / "batch.stderr").exists() else ""
    assert res.returncode == 0, res.stderr[-3000:] + stderr[-3000:]
    report = json.loads(result.read_text())
    assert report["returncode"] == 0, stderr[-3000:]
    assert [k["during"] for k in report["kills"]] == ["train", "play"]
    assert all(k["processes"] >= 2 for k in report["kills"])  # a raylet and at least the task's worker
    assert report["mp4_after_kill"] is False

    items = {it["id"]: it for it in json.loads((out / "batch-summary.json").read_text())["items"]}
    assert all(it["state"] == "done" for it in items.values()), items
    assert items["avatar"]["attempt"] >= 2 and items["avatar"]["resumed"] is True
    assert items["peter"]["attempt"] >= 2
    train_log = (out / ".pdgs-batch" / "avatar.log").read_text()
    assert train_log.count("--- attempt") >= 2 and "--resume" in train_log.split("--- attempt")[-1].splitlines()[0]

    # the same training, uninterrupted, without Ray, on as many threads as the task had (1 CPU: a
    # different thread count sums in another order, which changes the last bits)
    clean = tmp_path / "clean"
    code = "import sys\nfrom pdgs.trainer.cli import main\nsys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-P", "-c", code, str(obama), "--out", str(clean), *TRAIN_ARGS],
                          capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    a = torch.load(clean / "checkpoint.pt", weights_only=False)
    b = torch.load(out / "avatar" / "checkpoint.pt", weights_only=False)
    assert a["step"] == b["step"] == 8
    # what made them differs: the batch's run records its resume (trainer provenance), the rest is equal
    pa, pb = a.pop("provenance", None), b.pop("provenance", None)
    assert (pa is None) == (pb is None)
    if pb is not None:
        assert pb.get("resumed") and not pa.get("resumed")
    assert_same_state(a, b)

    import imageio_ffmpeg

    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out / "peter.mp4"))
    assert frames == 105  # 4.2 s at 25 fps: the whole utterance
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [".pdgs-batch"]  # no temporary file
