"""scripts/refresh_closure_pose.py: a trained run gets the closure pose of the current rule in a new
run folder, everything else in its checkpoint unchanged; it exports and refuses to overwrite."""

from __future__ import annotations

import importlib.util

import numpy as np
import torch

from pdgs.phonemes import BILABIALS, phone_to_id
from pdgs.trainer.checkpoint import load_checkpoint
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.visemes import closure_pose_of

from media import REPO

_spec = importlib.util.spec_from_file_location("refresh_closure_pose", REPO / "scripts" / "refresh_closure_pose.py")
refresh_closure_pose = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(refresh_closure_pose)


def test_refresh_sets_the_current_rules_pose_and_keeps_the_rest(tiny_bundle, tmp_path, capsys):
    run, _ = tiny_bundle
    before = load_checkpoint(run / "checkpoint.pt")
    old_pose = before["motion"]["closure_pose"].clone()
    before["motion"]["closure_pose"] += 0.01  # as a run of an older rule would have it
    torch.save(before, tmp_path / "checkpoint.pt")
    older = tmp_path / "older"
    older.mkdir()
    (tmp_path / "checkpoint.pt").rename(older / "checkpoint.pt")
    (older / "config.json").write_text((run / "config.json").read_text())

    out = tmp_path / "new"
    assert refresh_closure_pose.main([str(older), "--out", str(out)]) == 0
    assert "closure pose from" in capsys.readouterr().out
    after = load_checkpoint(out / "checkpoint.pt")
    ds = load_dataset(after["dataset"])
    want, _ = closure_pose_of(ds.neutral, ds.residuals, ds.phone_tokens, ds.train_ids, ds.articulation_ids,
                              [phone_to_id(p) for p in BILABIALS], project=ds.project)
    np.testing.assert_allclose(after["motion"]["closure_pose"].numpy(), want)
    np.testing.assert_allclose(want, old_pose.numpy(), atol=1e-6)  # the tiny run was trained with this rule
    for k, v in before["avatar"].items():
        torch.testing.assert_close(after["avatar"][k], v, rtol=0, atol=0)
    for k, v in before["motion"].items():
        if k != "closure_pose":
            torch.testing.assert_close(after["motion"][k], v, rtol=0, atol=0)
    assert (out / "config.json").is_file() and not (tmp_path / "new.partial").exists()

    from pdgs.trainer.export import export_bundle

    assert (export_bundle(out, tmp_path / "bundle") / "motion.onnx").is_file()
    assert refresh_closure_pose.main([str(older), "--out", str(out)]) == 2  # never over a folder
    assert "exists" in capsys.readouterr().err
