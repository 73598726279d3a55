"""Provenance: every shipped bundle says how it was made, with today's defaults and no overrides;
a run's config.json replays it; an old run is exported all the same, with what it lacks said."""

from __future__ import annotations

import json
import shlex
import subprocess
from pathlib import Path

import pytest
import torch

from pdgs.bundle_format import read_manifest

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.parent for p in (REPO / "exported_models").glob("*/bundle.json"))
# what a documented command may carry besides its inputs and outputs: no setting changes the method
TRAIN_FLAGS = {"--out", "--live", "--quiet"}
PREPARE_FLAGS = {"--out", "--audio", "--transcript", "--quiet"}
EXPORT_FLAGS = {"--out"}


def _flags(command: str) -> set[str]:
    return {a for a in shlex.split(command)[1:] if a.startswith("--")}


def test_the_shipped_bundles_are_found():
    assert {p.name for p in SHIPPED} >= {"obama", "andrew", "cnn_anchor", "obama_live"}


@pytest.mark.parametrize("bundle", SHIPPED, ids=[p.name for p in SHIPPED])
def test_a_shipped_bundle_was_made_by_the_documented_commands_with_todays_defaults(bundle):
    """The recorded pdgs-prepare / pdgs-train / pdgs-export commands carry no setting (no --set,
    --preset, --seed, --init-from ...), the code was committed, and the recorded training config is
    exactly what today's defaults resolve that command to: a change of defaults without retraining
    the shipped avatars fails here."""
    from pdgs.trainer.cli import build_parser, resolve_config
    from pdgs.trainer.config import to_dict

    manifest = read_manifest(bundle)
    prov = manifest.get("provenance")
    assert prov, f"{bundle.name}: bundle.json has no provenance"
    run, prepare, export = prov["run"], prov["dataset"]["made_by"], prov["export"]
    assert shlex.split(run["command"])[0] == "pdgs-train" and _flags(run["command"]) <= TRAIN_FLAGS, run["command"]
    assert shlex.split(prepare["command"])[0] == "pdgs-prepare" and _flags(prepare["command"]) <= PREPARE_FLAGS
    assert shlex.split(export["command"])[0] == "pdgs-export" and _flags(export["command"]) <= EXPORT_FLAGS
    for step in (run, prepare, export):
        assert step["commit"] != "unknown" and not step["commit"].endswith("-dirty"), step
    assert prov["init_from"] is None and prov["seconds"] > 0
    assert len(prov["dataset"]["manifest_sha256"]) == 64
    args = build_parser().parse_args(shlex.split(run["command"])[1:])
    assert manifest["training"]["config"] == json.loads(json.dumps(to_dict(resolve_config(args))))
    assert manifest["training"]["seed"] == resolve_config(args).seed


def test_a_runs_config_replays_it_and_a_bad_one_is_one_line(tiny_bundle, tmp_path, capsys):
    from pdgs.trainer.cli import build_parser, main, resolve_config
    from pdgs.trainer.config import from_dict

    run, _ = tiny_bundle
    recorded = json.loads((run / "config.json").read_text())
    assert recorded["provenance"]["run"] is None or "command" in recorded["provenance"]["run"]
    args = build_parser().parse_args(["DS", "--out", "R", "--config", str(run / "config.json")])
    assert resolve_config(args) == from_dict(recorded["config"])
    args = build_parser().parse_args(["DS", "--out", "R", "--config", str(run / "config.json"), "--seed", "7"])
    assert resolve_config(args).seed == 7  # the flags still apply on top
    bad = tmp_path / "bad.json"
    bad.write_text('{"config": {"loss": {"gate_weight": 1}}}')
    assert main(["DS", "--out", str(tmp_path / "r"), "--config", str(bad)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "loss.gate_weight" in err[0], err
    assert main(["DS", "--out", str(tmp_path / "r"), "--config", str(run / "config.json"), "--preset", "quick"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not both" in err[0], err


def test_resuming_a_run_of_removed_settings_is_one_line(tiny_bundle, tmp_path, capsys):
    from pdgs.trainer.checkpoint import load_checkpoint, save_checkpoint
    from pdgs.trainer.cli import main

    run, _ = tiny_bundle
    state = load_checkpoint(run / "checkpoint.pt")
    state["config"] = {**state["config"], "loss": {**state["config"]["loss"], "gate_weight": 0.0}}
    old = tmp_path / "old_run"
    old.mkdir()
    save_checkpoint(old / "checkpoint.pt", state)
    assert main([state["dataset"], "--out", str(old), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "loss.gate_weight" in err[0] and "older version" in err[0], err


def test_resuming_with_other_settings_is_one_line_and_the_same_ones_are_allowed(tiny_bundle, tmp_path, capsys):
    """A --resume never changes the method halfway: a flag or --set that differs from the run's own
    settings is refused before anything is written, naming it; the run's own settings pass."""
    from pdgs.trainer.checkpoint import load_checkpoint, save_checkpoint
    from pdgs.trainer.cli import build_parser, main, resolve_config, settings_given
    from pdgs.trainer.config import differences, from_dict, with_overrides

    run, _ = tiny_bundle
    state = load_checkpoint(run / "checkpoint.pt")
    copy = tmp_path / "run"
    copy.mkdir()
    save_checkpoint(copy / "checkpoint.pt", state)
    before = sorted(p.name for p in copy.iterdir())
    mouth = from_dict(state["config"]).loss.mouth_weight
    assert main([state["dataset"], "--out", str(copy), "--resume", "--quiet", "--set",
                 f"loss.mouth_weight={mouth + 1}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"loss.mouth_weight={mouth + 1} (not {mouth})" in err[0] and "--resume" in err[0], err
    assert sorted(p.name for p in copy.iterdir()) == before  # nothing written

    args = build_parser().parse_args(["DS", "--out", "R", "--resume", "--quiet", "--device", "cpu"])
    assert not settings_given(args)  # a bare --resume takes the run's settings, whatever they are
    args = build_parser().parse_args(["DS", "--out", "R", "--resume", "--live"])
    assert settings_given(args) and resolve_config(args).motion.lookahead == 4
    cfg = from_dict(state["config"])
    assert differences(cfg, cfg) == []
    assert differences(with_overrides(cfg, seed=cfg.seed + 1), cfg) == [f"seed={cfg.seed + 1} (not {cfg.seed})"]


def test_a_run_without_provenance_is_exported_with_what_it_lacks_said(tiny_bundle, tmp_path, capsys):
    from pdgs.trainer.checkpoint import load_checkpoint, save_checkpoint
    from pdgs.trainer.export import export_bundle

    run, _ = tiny_bundle
    state = load_checkpoint(run / "checkpoint.pt")
    state.pop("provenance", None)
    state["config"] = {**state["config"], "loss": {**state["config"]["loss"], "gate_weight": 0.0}}
    old = tmp_path / "old_run"
    old.mkdir()
    save_checkpoint(old / "checkpoint.pt", state)
    out = export_bundle(old, tmp_path / "bundle", made_by={"command": "pdgs-export old_run --out bundle"})
    err = capsys.readouterr().err
    assert "recorded no provenance" in err and "loss.gate_weight" in err
    manifest = read_manifest(out)
    assert manifest["provenance"]["export"]["command"].startswith("pdgs-export")
    assert "gate_weight" in manifest["training"]["config"]["loss"]  # recorded as the run had it


def test_a_run_records_its_command_dataset_and_time(obama, tmp_path):
    from pdgs.provenance import record
    from pdgs.trainer.train import Trainer

    from tiny_config import tiny

    made_by = record("pdgs-train", [str(obama), "--out", str(tmp_path / "r")])
    tr = Trainer(obama, tmp_path / "r", tiny(canonical=2, joint=0), progress=False, made_by=made_by)
    tr.run()
    saved = json.loads((tmp_path / "r" / "config.json").read_text())["provenance"]
    assert saved["run"]["command"] == f"pdgs-train {obama} --out {tmp_path / 'r'}"
    assert saved["dataset"]["made_by"]["command"].startswith("pdgs-prepare ")
    assert saved["seconds"] > 0
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=False)
    assert ckpt["provenance"]["seconds"] == saved["seconds"]


def test_the_commit_of_a_source_tree_says_when_it_is_dirty(tmp_path):
    from pdgs.provenance import source_commit

    def git(*a):
        subprocess.run(["git", "-C", str(tmp_path), *a], check=True, capture_output=True)

    assert source_commit(tmp_path) is None  # not a repository
    git("init", "-q")
    (tmp_path / "f.txt").write_text("a")
    git("add", "f.txt")
    git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "x")
    clean = source_commit(tmp_path)
    assert len(clean) == 40
    (tmp_path / "f.txt").write_text("b")
    assert source_commit(tmp_path) == clean + "-dirty"
