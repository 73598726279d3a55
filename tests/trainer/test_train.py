"""pdgs-train on a tiny real dataset: gradients everywhere, the three fusion variants, falling
loss, resume equal to an uninterrupted run, and one-line errors."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from pdgs.trainer.avatar import Avatar
from pdgs.trainer.cli import main
from pdgs.trainer.motion import FUSIONS
from pdgs.trainer.prepare.dataset import FORMAT_VERSION
from pdgs.trainer.train import Trainer

from tiny_config import tiny


def _assert_same_gaussians(a, b):
    """Every Gaussian parameter equal; with a follow field its grid and the weights it gives (the
    per-Gaussian `follow` then only holds the values as last saved)."""
    for k in Avatar.PARAMS:
        if k == "follow" and a.follow_grid is not None:
            torch.testing.assert_close(a.follow_grid, b.follow_grid, rtol=0, atol=0)
            torch.testing.assert_close(a.follow_weights(), b.follow_weights(), rtol=0, atol=0)
            continue
        torch.testing.assert_close(getattr(a, k), getattr(b, k), rtol=0, atol=0)


def test_gradients_reach_every_parameter_of_both_streams_and_all_gaussians(obama, tmp_path):
    for fusion in FUSIONS:
        tr = Trainer(obama, tmp_path / fusion, tiny(canonical=0, joint=3, fusion=fusion), progress=False)
        tr.train_step()  # the output heads start at zero: the second step reaches everything
        tr.train_step()
        for k in Avatar.PARAMS:  # with the follow field (the default) it learns instead of `follow`
            k = "follow_grid" if k == "follow" and tr.avatar.follow_grid is not None else k
            g = getattr(tr.avatar, k).grad
            assert g is not None and g.abs().sum() > 0, (fusion, k)
        dead = [n for n, p in tr.motion.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
        if fusion == "none":
            dead = [n for n in dead if not n.startswith("phoneme_")]
        assert not dead, (fusion, dead)
        s = tr.motion.streams(*tr.data.windows(np.array([5]), 4, 0, 60))
        assert s["g"].shape == s["h"].shape
        if fusion == "gated":
            assert (s["g"] >= 0).all() and (s["g"] <= 1).all()


def test_loss_falls_on_a_real_crop(obama, tmp_path):
    tr = Trainer(obama, tmp_path / "run", tiny(canonical=40, joint=0), progress=False)
    tr.run()
    losses = [h["image"] for h in tr.history]
    assert np.mean(losses[-8:]) < 0.8 * np.mean(losses[:8])


def test_resume_equals_uninterrupted(obama, tmp_path):
    cfg = tiny(canonical=6, joint=6)
    full = Trainer(obama, tmp_path / "full", cfg, progress=False)
    full.run()
    part = Trainer(obama, tmp_path / "part", cfg, progress=False)
    part.run(max_steps=7)  # stops in Stage 2, after a densification
    del part
    resumed = Trainer(obama, tmp_path / "part", cfg, resume=True, progress=False)
    assert resumed.step == 7
    resumed.run()
    assert resumed.step == full.step == 12
    _assert_same_gaussians(resumed.avatar, full.avatar)
    for (n, a), (_, b) in zip(resumed.motion.named_parameters(), full.motion.named_parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=n)
    rows = [json.loads(x) for x in (tmp_path / "part" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == list(range(1, 13))


def _field_trains_resumes_and_exports(dataset, tmp_path, setting: str, grid: str, values, key: str) -> Trainer:
    """A learned field (the Avatar parameter `grid`, switched on by `setting`): it trains off 0, a
    run killed and resumed ends with it exactly as an uninterrupted one, and the bundle's
    binding.npz[key] is `values(avatar)` of the run. -> the uninterrupted run's Trainer."""
    from pdgs.trainer.export import export_bundle

    cfg = tiny(canonical=6, joint=2, **{setting: 1e-2})
    full = Trainer(dataset, tmp_path / "full", cfg, progress=False)
    full.run()
    assert getattr(full.avatar, grid) is not None and float(getattr(full.avatar, grid).abs().max()) > 0
    part = Trainer(dataset, tmp_path / "part", cfg, progress=False)
    part.run(max_steps=5)
    del part
    resumed = Trainer(dataset, tmp_path / "part", cfg, resume=True, progress=False)
    resumed.run()
    torch.testing.assert_close(getattr(resumed.avatar, grid), getattr(full.avatar, grid), rtol=0, atol=0)
    with torch.no_grad():
        want = values(full.avatar).numpy()
    binding = np.load(export_bundle(tmp_path / "full", tmp_path / "bundle") / "binding.npz")
    np.testing.assert_allclose(binding[key], want, atol=1e-7)
    return full


def test_the_follow_field_trains_resumes_and_exports(obama, tmp_path):
    """optim.lr_follow (on by default) learns the follow field (optim.follow_cell): the checkpoint keeps it, a
    resumed run continues it exactly, and the bundle's follow weights are its values; follow_cell 0
    is the weight per Gaussian of before."""
    _field_trains_resumes_and_exports(obama, tmp_path, "optim.lr_follow", "follow_grid", Avatar.follow_weights,
                                      "follow")
    per_gaussian = Trainer(obama, tmp_path / "old", tiny(canonical=1, joint=0, **{"optim.lr_follow": 1e-2,
                                                                                  "optim.follow_cell": 0.0}),
                           progress=False)
    assert per_gaussian.avatar.follow_grid is None


def test_the_audio_branch_term_trains_the_decoder_on_the_audio_alone(obama, tmp_path):
    """loss.audio_branch_weight adds its weight times the audio branch's distance to the tracked lips
    (the decoder on h alone, g = 0; logged as `audio_branch`); 0 leaves the losses as they were."""
    def losses(weight):
        tr = Trainer(obama, tmp_path / f"audio{weight}", tiny(canonical=0, joint=1,
                                                             **{"loss.audio_branch_weight": weight}), progress=False)
        with torch.no_grad():
            tr.motion.lip_decoder[-1].weight.normal_(0, 1e-3)
        _, total, terms = tr.motion_losses(tr.data.train_ids[:4])
        return tr, total, terms

    off, total_off, terms_off = losses(0.0)
    on, total_on, terms_on = losses(0.5)
    assert "audio_branch" not in terms_off and terms_on["audio_branch"] > 0
    torch.testing.assert_close(total_on - total_off, torch.tensor(0.5 * terms_on["audio_branch"]), atol=1e-5, rtol=0)


def test_end_to_end_cli_writes_checkpoint_previews_and_logs(obama, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main([str(obama), "--out", str(out), "--canonical-steps", "3", "--joint-steps", "3",
                 "--resolution", "64", "--no-compile", "--quiet", "--fusion", "concat"]) == 0
    for name in ("checkpoint.pt", "metrics.jsonl", "config.json", "loss.png", "preview/latest.png"):
        assert (out / name).is_file(), name
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["perceptual"] == "d-ssim" and cfg["config"]["motion"]["fusion"] == "concat"
    assert "D-SSIM" in capsys.readouterr().err


def test_bad_datasets_are_one_line_errors(obama, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(obama, bad)
    manifest = json.loads((bad / "dataset.json").read_text())
    manifest["format_version"] = 99
    (bad / "dataset.json").write_text(json.dumps(manifest))
    assert main([str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "format_version 99" in capsys.readouterr().err
    manifest["format_version"] = FORMAT_VERSION
    (bad / "dataset.json").write_text(json.dumps(manifest))
    (bad / "split.json").write_text(json.dumps({"n_frames": 75, "train": [0, 75], "test": [75, 75]}))
    assert main([str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "no train or no test frames" in capsys.readouterr().err
    assert main([str(tmp_path / "o"), "--out", str(tmp_path / "o2"), "--resume"]) == 2
    assert "no checkpoint.pt" in capsys.readouterr().err


def test_stage2_variants_start_from_one_stage1_checkpoint(obama, tmp_path):
    base = Trainer(obama, tmp_path / "gated", tiny(canonical=4, joint=2), progress=False)
    base.run()
    stage1 = tmp_path / "gated" / "checkpoint_stage1.pt"
    assert stage1.is_file()
    other = Trainer(obama, tmp_path / "none", tiny(canonical=4, joint=2, fusion="none"), progress=False,
                    init_from=stage1)
    assert other.step == 4 and other.motion.cfg.fusion == "none"
    ref = torch.load(stage1, weights_only=False)["avatar"]["means"]
    torch.testing.assert_close(other.avatar.means.detach(), ref, rtol=0, atol=0)
    other.run()
    assert other.step == 6
    # Stage 2's frame order comes from its own seed: seeds of one variant differ, one seed repeats.
    def order(seed):
        t = Trainer(obama, tmp_path / f"s{seed}", tiny(canonical=4, joint=2, seed=seed), progress=False,
                    init_from=stage1)
        return [int(t.rng.choice(t.data.train_ids)) for _ in range(16)]

    assert order(0) == order(0) != order(1)
    with pytest.raises(Exception, match="past Stage 1"):
        Trainer(obama, tmp_path / "x", tiny(canonical=4, joint=2), progress=False,
                init_from=tmp_path / "gated" / "checkpoint.pt")


def test_quick_fast_speed_settings_train_and_resume_exactly(obama, tmp_path, monkeypatch):
    import dataclasses

    from pdgs.trainer import train as train_module
    from pdgs.trainer.config import PRESETS

    cfg = dataclasses.replace(tiny(canonical=4, joint=3), speed=dataclasses.replace(PRESETS["quick-fast"].speed,
                                                                                   coarse_steps=2))
    sizes, regions = [], []
    real_render = train_module.render

    def spy(*args, **kw):
        sizes.append(kw["camera"].width)
        regions.append(kw["region"])
        return real_render(*args, **kw)

    monkeypatch.setattr(train_module, "render", spy)
    full = Trainer(obama, tmp_path / "full", cfg, progress=False)
    full.run()
    assert sizes[:3] == [32, 32, 64]  # the first 2 Stage 1 steps at half size
    assert regions[:4] == [None] * 4 and all(r is not None for r in regions[4:7])  # Stage 2: the face
    assert all(np.isfinite(r["loss"]) for r in full.history)
    part = Trainer(obama, tmp_path / "part", cfg, progress=False)
    part.run(max_steps=5)
    del part
    resumed = Trainer(obama, tmp_path / "part", cfg, resume=True, progress=False)
    resumed.run()
    _assert_same_gaussians(resumed.avatar, full.avatar)


def _geometry_only_motion_gradient(dataset, tmp_path) -> torch.Tensor:
    """The motion generator's gradient from the geometry terms alone, on the frames a fresh tiny
    Trainer's first train_step draws (its output heads nudged off zero as the callers do)."""
    cfg = tiny(canonical=0, joint=3)
    tr = Trainer(dataset, tmp_path / "geometry_only", cfg, progress=False)
    with torch.no_grad():
        tr.motion.lip_decoder[-1].weight.normal_(0, 1e-3)
    ids = tr.data.train_ids  # the frames train_step draws
    batch = np.concatenate([[int(tr.rng.choice(ids, p=tr.frame_draw))], tr.rng.choice(ids, cfg.loss.motion_batch - 1)])
    _, total, _ = tr.motion_losses(batch)
    total.backward()
    return torch.cat([p.grad.flatten() for p in tr.motion.parameters() if p.grad is not None])


def test_tracked_render_share_renders_the_tracked_deformation_and_leaves_the_motion_to_the_geometry(
        obama, tmp_path):
    """loss.tracked_render_share = 1: every Stage 2 image step renders the tracked residual (the
    logged PSNR is that render's), and the motion generator's gradient is the geometry terms' alone;
    at 0 the predicted deformation is rendered and the image loss reaches the motion generator."""
    import dataclasses

    from pdgs.trainer.train import psnr

    def step(share):
        cfg = tiny(canonical=0, joint=3)
        cfg = dataclasses.replace(cfg, loss=dataclasses.replace(cfg.loss, tracked_render_share=share))
        tr = Trainer(obama, tmp_path / f"s{share}", cfg, progress=False)
        with torch.no_grad():  # heads away from zero, so that the image loss reaches the motion at step 1
            tr.motion.lip_decoder[-1].weight.normal_(0, 1e-3)
        replay = np.random.default_rng()
        replay.bit_generator.state = tr.rng.bit_generator.state
        t = int(replay.choice(tr.data.train_ids, p=tr.frame_draw))  # the frame train_step draws first
        with torch.no_grad():
            img, _ = tr.render_frame(t, tr.data.residuals[t])
            tracked_psnr = psnr(img, tr.data.frame(t))
        logs = tr.train_step()
        motion = torch.cat([p.grad.flatten() for p in tr.motion.parameters() if p.grad is not None])
        return logs, tracked_psnr, motion

    logs, tracked_psnr, tracked = step(1.0)
    assert logs["tracked_render"] == 1 and logs["psnr"] == pytest.approx(tracked_psnr, abs=1e-4)
    joint_logs, _, joint = step(0.0)
    assert "tracked_render" not in joint_logs and not torch.allclose(joint, tracked)
    alone = _geometry_only_motion_gradient(obama, tmp_path)
    torch.testing.assert_close(tracked, alone)


def test_the_standard_preset_trains_and_exports_an_sh3_bundle(obama, tmp_path):
    """The GPU preset, its own seeding and SH degree 3, for two steps on the 128 px fixture (the
    resolution is capped at the dataset's size): the bundle's PLY holds degree-3 colours that the
    player reads, and the densification budget is the preset's."""
    from pdgs.player.bundle import load_bundle
    from pdgs.trainer.config import PRESETS, with_overrides
    from pdgs.trainer.export import export_bundle

    preset = PRESETS["standard"]
    assert (preset.resolution, preset.seeding.sh_degree, preset.densify.budget) == (512, 3, 100_000)
    cfg = with_overrides(preset, canonical_steps=1, joint_steps=1, preview_every=1000, checkpoint_every=1000)
    tr = Trainer(obama, tmp_path / "run", cfg, progress=False)
    assert tr.data.res == 128 and tr.avatar.sh_rest.shape[1] == 15
    tr.run()
    bundle = load_bundle(export_bundle(tmp_path / "run", tmp_path / "bundle"))
    assert bundle.cloud.sh_degree == 3 and len(bundle.cloud) == len(tr.avatar)


def test_set_overrides_any_setting_and_refuses_unknown_keys(obama, tmp_path, capsys):
    from pdgs.trainer.config import PRESETS, parse_setting, with_overrides

    cfg = with_overrides(PRESETS["quick"], **dict(map(parse_setting, ["loss.mouth_weight=1.5", "seed=3",
                                                                      "motion.expression_on_lips=false"])))
    assert cfg.loss.mouth_weight == 1.5 and cfg.seed == 3 and cfg.motion.expression_on_lips is False
    for bad in ("loss.nope=1", "nope=1", "loss.mouth_weight", "motion.audio_dropout=2", "optim.wd_motion=-1",
                "loss.blink_frame_share=1", "loss.closed_lip_frame_share=-0.1", "loss.gate_weight=1"):
        assert main([str(obama), "--out", str(tmp_path / "r"), "--set", bad, "--quiet"]) != 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("pdgs-train: error: --set"), err
    assert not (tmp_path / "r" / "checkpoint.pt").exists()


def test_the_motion_generators_weight_decay_reaches_its_optimizer(obama, tmp_path):
    from pdgs.trainer.config import with_overrides

    default = Trainer(obama, tmp_path / "a", tiny(canonical=0, joint=0), progress=False)
    assert default.mopt.param_groups[0]["weight_decay"] == pytest.approx(0.01)  # AdamW's default, as before
    cfg = with_overrides(tiny(canonical=0, joint=0), **{"optim.wd_motion": 0.25})
    tr = Trainer(obama, tmp_path / "b", cfg, progress=False)
    assert tr.mopt.param_groups[0]["weight_decay"] == pytest.approx(0.25)


def _moved_render(trainer, warp):
    """A stand-in for Trainer.render_frame: the real frame moved by the pixel warp [2, 3]."""
    import cv2

    def render(t, deform, data=None, region=None):
        real = (trainer.data.frame(t).numpy() * 255).astype(np.uint8)
        out = cv2.warpAffine(real, warp, real.shape[1::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        return torch.as_tensor(out.astype(np.float32) / 255.0), None

    return render


def test_torso_refine_moves_the_track_by_the_warp_from_the_render_to_the_real_frame(obama, tmp_path, monkeypatch):
    """torso_refine: after its Stage 1 steps (evenly spaced), and torso_refine_joint's of Stage 2, the
    track of every frame is corrected by the affine warp that brings the avatar's render onto the real
    frame below the chin. Renders that are the real frames moved by a known warp: every point's pixel
    moves back by it, at its depth."""

    cfg = dataclasses.replace(tiny(canonical=6, joint=6, torso_refine=2, torso_refine_joint=1),
                              resolution=128, head_refine=False)  # a band of 25 rows; the head's own test below
    trainer = Trainer(obama, tmp_path / "run", cfg, progress=False)
    assert trainer.torso_refine_steps() == {2, 4, 9}
    assert "nothing to refine" in trainer.refine_tracks()[0]  # the identity track: the torso does not follow
    shift = np.array([[1.0, 0.0, 0.9], [0.0, 1.0, -0.6]])  # the render is the real frame moved by this

    track = np.tile(np.eye(3, 4, dtype=np.float32), (trainer.ds.n_frames, 1, 1))
    track[:, 0, 2] = 0.01  # the torso follows the frames (a small shift, x by 1 % of the depth)
    trainer.torso = torch.as_tensor(track)
    monkeypatch.setattr(trainer, "render_frame", _moved_render(trainer, shift))
    poses = trainer.data.poses.clone()
    trainer.refine_tracks()
    assert torch.equal(trainer.data.poses, poses)  # head_refine off: the head poses stay
    cam = trainer.data.camera
    point = np.array([(64 - cam.cx) / cam.fx * 0.9, (115 - cam.cy) / cam.fy * 0.9, 0.9])  # in the band

    def pixel(a):
        x = a[:, :3] @ point + a[:, 3]
        return np.array([cam.fx * x[0] / x[2] + cam.cx, cam.fy * x[1] / x[2] + cam.cy])

    moves = np.stack([pixel(new) - pixel(old) for new, old in zip(trainer.torso.numpy().astype(np.float64),
                                                                  track.astype(np.float64), strict=True)])
    np.testing.assert_allclose(np.median(moves, 0), -shift[:, 2], atol=0.25)

    calls = []
    monkeypatch.setattr(Trainer, "refine_tracks", lambda self: calls.append(self.step) or ["refined"])
    Trainer(obama, tmp_path / "run2", cfg, progress=False).run()
    assert calls == [2, 4, 9]


def test_head_refine_moves_each_frame_pose_so_its_render_lands_on_the_real_head(obama, tmp_path, monkeypatch):
    """head_refine: renders that are the real frames shifted by a known 1.2 px: the refined pose of
    every frame takes the head centre's pixel back by that shift, stays rigid, and is what a resumed
    run (its checkpoint) and later renders use."""

    cfg = dataclasses.replace(tiny(canonical=6, joint=6, torso_refine=1, torso_refine_joint=0, head_refine=True),
                              resolution=128)
    trainer = Trainer(obama, tmp_path / "run", cfg, progress=False)
    shift = np.array([[1.0, 0.0, -1.2], [0.0, 1.0, 0.0]])

    monkeypatch.setattr(trainer, "render_frame", _moved_render(trainer, shift))
    before = trainer.data.poses.numpy().astype(np.float64)
    lines = trainer.refine_tracks()
    assert any(line.startswith("head poses refined") for line in lines), lines
    after = trainer.data.poses.numpy().astype(np.float64)
    cam = trainer.data.camera
    centre = np.asarray(trainer.ds.neutral, np.float64)[:468].mean(0)

    def pixel(p):
        x = p[:3, :3] @ centre + p[:3, 3]
        return np.array([cam.fx * x[0] / x[2] + cam.cx, cam.fy * x[1] / x[2] + cam.cy])

    moves = np.stack([pixel(a) - pixel(b) for a, b in zip(after, before, strict=True)])
    np.testing.assert_allclose(np.median(moves, 0), -shift[:, 2], atol=0.25)  # W = the shift: moved by W^-1
    rot = after[:, :3, :3]
    np.testing.assert_allclose(rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-5)
    trainer.out.mkdir(parents=True, exist_ok=True)
    trainer.save()
    resumed = Trainer(obama, tmp_path / "run", cfg, resume=True, progress=False)
    torch.testing.assert_close(resumed.data.poses, trainer.data.poses, rtol=0, atol=0)
