"""Runs killed with SIGKILL through the command line (issue 14): pdgs-train resumes to the same final
checkpoint as an uninterrupted run, bit for bit; pdgs-prepare redoes only the stage it was killed
in and leaves no half-written file; pdgs-export leaves no bundle that looks complete."""

from __future__ import annotations

import json
import random
from pathlib import Path

import killing
import torch
from killing import assert_same_state, kill_when, leftovers, python_cli, run

from media import FACE_VIDEO_30FPS, FACE_WAV

# The CLI with the tests' tiny preset registered (few Gaussians, a small motion generator).
TINY_PRESET = ("from tiny_config import tiny\nfrom pdgs.trainer import config\n"
               "config.PRESETS['tiny'] = tiny(canonical=4, joint=4)")


def _train(dataset: Path, out: Path) -> list[str]:
    resume = ["--resume"] if (out / "checkpoint.pt").is_file() else []
    return python_cli("pdgs.trainer.cli:main", [str(dataset), "--out", str(out), "--preset", "tiny",
                                                "--checkpoint-every", "1", "--quiet", *resume], TINY_PRESET)


def _rows(out: Path) -> int:
    path = out / "metrics.jsonl"
    return path.read_text().count("\n") if path.is_file() else 0


def test_train_killed_mid_checkpoint_and_mid_step_resumes_bit_for_bit(obama, tmp_path):
    ref = tmp_path / "uninterrupted"
    done = run(_train(obama, ref))
    assert done.returncode == 0, done.stderr[-2000:]

    out = tmp_path / "killed"
    rng = random.Random(14)
    kills = 0
    # 1: while a checkpoint is being written (its temporary file exists)
    code = kill_when(_train(obama, out), lambda: any(out.glob(".checkpoint.pt.*")))
    kills += code is None
    # 2, 3: at a random moment of a step (after the previous step's log line)
    for _ in range(2):
        if code is not None:
            break
        before = _rows(out) if (out / "checkpoint.pt").is_file() else 0
        code = kill_when(_train(obama, out), lambda b=before: _rows(out) > b, delay=rng.uniform(0.0, 0.4))
        kills += code is None
    for _ in range(3):  # then run to the end
        if code == 0:
            break
        finished = run(_train(obama, out))
        code = finished.returncode
    assert code == 0
    assert kills >= 2, "the runs ended before they could be killed"

    a = torch.load(ref / "checkpoint.pt", weights_only=False)
    b = torch.load(out / "checkpoint.pt", weights_only=False)
    assert b["step"] == a["step"] == 8
    # what made them differs (the resumed run records its resumes, its own seconds and times)
    pa, pb = a.pop("provenance"), b.pop("provenance")
    assert pa["run"]["command"].startswith("pdgs-train ") and "resumed" not in pa
    assert all(r["command"].endswith("--resume") for r in pb.get("resumed", [])) and pb["seconds"] > 0
    assert pa["dataset"] == pb["dataset"]
    assert_same_state(a, b)
    steps = [json.loads(x)["step"] for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 9))
    assert leftovers(out) == []  # the killed writes' temporary files are gone


def _prepare(out: Path) -> list[str]:
    return python_cli("pdgs.trainer.prepare.cli:main", [
        str(FACE_VIDEO_30FPS), "--audio", str(FACE_WAV), "--out", str(out), "--size", "128", "--max-seconds", "3",
        "--quiet"])


def _manifests(out: Path) -> dict[str, tuple[int, str]]:
    """stage -> (mtime ns, content) of its manifest under stages/."""
    return {p.stem: (p.stat().st_mtime_ns, p.read_text()) for p in (out / "stages").glob("*.json")}


def _assert_whole(path: Path) -> None:
    """Every file under `path` at its final (non-hidden) name reads completely."""
    import cv2
    import numpy as np

    for p in path.rglob("*"):
        if p.is_dir() or any(part.startswith(".") for part in p.relative_to(path).parts):
            continue
        if p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".npy":
            np.load(p)
        elif p.suffix in (".png", ".jpg"):
            assert cv2.imread(str(p), cv2.IMREAD_UNCHANGED) is not None, p
        elif p.suffix == ".wav":
            import soundfile

            soundfile.read(str(p))


def test_prepare_killed_mid_stage_redoes_only_that_stage(tmp_path):
    out = tmp_path / "ds"
    # killed while tracking faces: decode, features and split are done by then
    code = kill_when(_prepare(out), lambda: (out / "stages" / "split.json").is_file(),
                     delay=random.Random(14).uniform(0.2, 1.5))
    assert code is None, f"pdgs-prepare ended before it could be killed: {killing.last_stderr}"
    assert not (out / "dataset.json").exists()  # the manifest a dataset is read by is written last
    _assert_whole(out)
    before = _manifests(out)
    assert {"decode", "split"} <= set(before) and "preview" not in before
    frames_inode = (out / "frames").stat().st_ino

    again = run(_prepare(out))
    assert again.returncode == 0, again.stderr[-2000:]
    after = _manifests(out)
    for name, m in before.items():  # finished stages are skipped, their manifests untouched
        assert after[name] == m, name
    redone = set(after) - set(before)
    assert "preview" in redone and "decode" not in redone
    assert (out / "frames").stat().st_ino == frames_inode  # decode's output was not rewritten
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["n_frames"] == 75
    assert leftovers(out) == []
    _assert_whole(out)


def test_export_killed_leaves_no_bundle_that_looks_complete(tiny_bundle, tmp_path):
    from pdgs.player.bundle import load_bundle

    run_dir, _ = tiny_bundle
    out = tmp_path / "exported" / "avatar"
    cmd = python_cli("pdgs.trainer.export_cli:main", [str(run_dir), "--out", str(out)])
    rng = random.Random(14)
    for _ in range(2):  # a first export, then one over the bundle the second run made
        had = out.is_dir()
        code = kill_when(cmd, lambda: any(out.parent.glob(".avatar.tmp-*")), delay=rng.uniform(0.0, 0.5))
        assert code is None, f"pdgs-export ended before it could be killed: {killing.last_stderr}"
        if had:
            load_bundle(out)  # the previous bundle is still whole
        else:
            assert not out.exists()
        assert [p.name for p in out.parent.iterdir() if not p.name.startswith(".")] == (["avatar"] if had else [])
        done = run(cmd)
        assert done.returncode == 0, done.stderr[-2000:]
        load_bundle(out)  # checksums verified
        assert leftovers(out.parent) == []  # the killed export's temporary folder is gone
