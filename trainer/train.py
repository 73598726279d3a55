"""The PD-GS training loop: Stage 1 fits the canonical avatar with the tracked face motion and
adaptive densification; Stage 2 trains the dual-stream motion generator jointly with the
Gaussians from audio and phonemes. Resumable, deterministic for a seed."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from pdgs.atomic import atomic_write_text, remove_leftovers
from pdgs.checksum import sha256_file
from pdgs.errors import PdgsError
from pdgs.phonemes import BILABIALS, SIL, SP, VOCAB_SIZE, phone_to_id
from pdgs.pixels import resize_square
from pdgs.png import write_png
from pdgs.torso_motion import as_motion, identity_track
from pdgs.trainer.avatar import Avatar
from pdgs.trainer.checkpoint import FILENAME, load_checkpoint, save_checkpoint
from pdgs.trainer.config import TrainConfig, differences, from_dict, to_dict
from pdgs.trainer.data import TrainingData
from pdgs.trainer.densify import Densifier
from pdgs.trainer.head_track import centre_shift, corrected_poses, head_mask
from pdgs.trainer.losses import (
    Lpips,
    closure_frame_weights,
    draw_shares,
    dssim,
    frame_draw_probabilities,
    l1,
    lip_gap_loss,
    lip_landmark_loss,
    mouth_l1,
    weighted_mean,
)
from pdgs.trainer.motion import MotionGenerator
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.prepare.integrity import check_frames
from pdgs.trainer.prepare.rest import lip_gap
from pdgs.trainer.prepare.topology import N_MESH, SUBNASALE
from pdgs.trainer.preview import comparison_strip, plot_losses
from pdgs.trainer.render import rasterize, render
from pdgs.trainer.seed import seed_avatar
from pdgs.trainer.speedups import crop_to_region, face_region
from pdgs.trainer.torso import CHIN, band_start, corrected_track, intrinsics, refine_mask, residual_warp, torso_fit
from pdgs.trainer.visemes import closure_pose_of

STAGE1_FILENAME = "checkpoint_stage1.pt"
_LR_KEYS = {"means": "lr_means", "log_scales": "lr_scales", "quats": "lr_quats", "opacity_raw": "lr_opacity",
            "sh_dc": "lr_sh", "sh_rest": "lr_sh", "follow": "lr_follow", "follow_grid": "lr_follow"}


def _config_of(ckpt: dict, path) -> TrainConfig:
    """A checkpoint's settings, or one line saying why it cannot go on (settings since removed)."""
    try:
        return from_dict(ckpt["config"])
    except ValueError as exc:
        raise PdgsError(f"{path}: {exc}: trained by an older version; pdgs-export still exports it") from None


def _with_new_groups(saved: dict, optimizer: torch.optim.Optimizer) -> dict:
    """A Gaussian optimiser state saved before a parameter was added (Avatar.PARAMS grew): the
    new parameters' groups appended with no moments, so the run resumes as it was trained."""
    have = {g["name"] for g in saved["param_groups"]}
    groups = [dict(g) for g in saved["param_groups"]]
    next_id = 1 + max((i for g in groups for i in g["params"]), default=-1)
    for g in optimizer.state_dict()["param_groups"]:
        if g["name"] not in have:
            groups.append({**g, "params": [next_id]})
            next_id += 1
    order = {g["name"]: i for i, g in enumerate(optimizer.param_groups)}
    groups.sort(key=lambda g: order[g["name"]])
    return {"state": saved["state"], "param_groups": groups}


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    mse = float((a - b).square().mean())
    return float("inf") if mse == 0 else -10.0 * math.log10(mse)


class Trainer:
    """One training run in `out_dir` (checkpoint.pt, metrics.jsonl, preview/, loss.png)."""

    def __init__(self, dataset: str | Path, out_dir: str | Path, cfg: TrainConfig, device: str | None = None,
                 lpips_weights: list[str] | None = None, resume: bool = False, progress: bool = True,
                 init_from: str | Path | None = None, made_by: dict | None = None, settings_given: bool = False):
        """settings_given (with resume): the command set settings of its own; they must be the run's
        (a resume never changes the method halfway), else one line naming them.
        init_from: a Stage 1 checkpoint (e.g. RUN/checkpoint_stage1.pt) to start Stage 2 from,
        with a fresh motion generator of this config's fusion: the ablation's shared canonical avatar.
        made_by: the command's provenance (pdgs.provenance.record), kept with the run (`provenance`)."""
        self.out = Path(out_dir)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.progress = progress
        ckpt = None
        if resume:
            if not (self.out / FILENAME).exists():
                raise PdgsError(f"{self.out}: --resume given but there is no {FILENAME} to resume from")
            ckpt = load_checkpoint(self.out / FILENAME, map_location=self.device)
            stored = _config_of(ckpt, self.out / FILENAME)
            if settings_given and cfg != stored:
                raise PdgsError(f"{self.out}: --resume goes on with the run's own settings, and this command's "
                                f"differ: {', '.join(differences(cfg, stored))} (drop them, or train into a new --out)")
            cfg = stored
            dataset = ckpt["dataset"]
        elif init_from is not None:
            ckpt = load_checkpoint(init_from, map_location=self.device)
            if ckpt["step"] > _config_of(ckpt, init_from).canonical_steps:
                raise PdgsError(f"{init_from}: step {ckpt['step']} is past Stage 1; "
                                "--init-from takes a Stage 1 checkpoint")
            if Path(ckpt["dataset"]).resolve() != Path(dataset).resolve():
                raise PdgsError(f"{init_from} was trained on {ckpt['dataset']}, not on {dataset}")
            ckpt.pop("motion")
            ckpt.pop("mopt")
        self.cfg = cfg
        self.ds = load_dataset(dataset)
        self.provenance = self._provenance(ckpt, made_by, init_from)
        check_frames(self.ds)  # a missing or cut-short frame: one line now, not a crash hours in
        self.data = TrainingData(self.ds, min(cfg.resolution, self.ds.size), self.device)
        sp = cfg.speed  # the first Stage 1 steps at a coarse size (SpeedConfig)
        self.coarse = (TrainingData(self.ds, max(16, round(self.data.res * sp.coarse_scale)), self.device)
                       if sp.coarse_steps > 0 else None)
        if sp.threads > 0:
            torch.set_num_threads(sp.threads)
        self.lpips = Lpips.load(lpips_weights).to(self.device) if lpips_weights else None
        lc = cfg.loss
        self.closure_weights = torch.as_tensor(closure_frame_weights(  # [T] per-frame motion-loss weights
            np.asarray(self.ds.phone_tokens), [phone_to_id(p) for p in BILABIALS], [phone_to_id(SIL), phone_to_id(SP)],
            lc.closure_bilabial_weight, lc.closure_pause_weight), device=self.device)
        gaps = lip_gap(np.asarray(self.ds.landmarks))  # [T] the tracked lip gap over the mouth width
        self.frame_draw = frame_draw_probabilities(  # [train frames] or None (uniform)
            np.asarray(self.ds.blink), self.data.train_ids, lc.blink_frame_share, lip_gap=gaps,
            lip_share=lc.closed_lip_frame_share)
        if self.frame_draw is not None:
            shares = draw_shares(self.frame_draw, np.asarray(self.ds.blink), self.data.train_ids, lip_gap=gaps)
            print("pdgs-train: image draws: " + "; ".join(
                f"closed {k} {n} of {len(self.data.train_ids)} frames, {s:.2f} of the draws"
                for k, (n, s) in shares.items()), file=sys.stderr)
        self.perceptual = "lpips" if self.lpips is not None else "d-ssim"
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        if ckpt is None:
            avatar, self.seed_info = seed_avatar(self.ds, cfg.seeding, self.rng)
            self.avatar = avatar.to(self.device)
            if cfg.optim.lr_follow > 0 and cfg.optim.follow_cell > 0:
                self.avatar.use_follow_field(*self._follow_field_box(cfg.optim.follow_cell))
            self.step = 0
        else:
            self.avatar = Avatar(**{k: v.to(self.device) for k, v in ckpt["avatar"].items()})
            self.seed_info = ckpt["seed_info"]
            self.step = ckpt["step"]
        self.extent = self._extent() if ckpt is None else float(ckpt["extent"])
        # [T, 3, 4] the torso's motion since the seeding frame, camera space [A | s] (identity: off); measured once
        # per run and kept in the checkpoint, so that a resumed run and its export use the same track
        torso = identity_track(self.ds.n_frames)
        if ckpt is not None and "torso" in ckpt:
            torso = as_motion(np.asarray(ckpt["torso"])).astype(np.float32)  # (a translation in runs of before)
        elif cfg.torso_track:
            fit = torso_fit(self.ds, int(self.seed_info["seed_frame"]))
            torso = fit.track
            print(f"pdgs-train: {fit.describe()}", file=sys.stderr)
        self.torso = torch.as_tensor(torso, device=self.device)
        if ckpt is not None and "head_pose" in ckpt:  # the head poses as the run's passes refined them
            self._set_poses(np.asarray(ckpt["head_pose"], np.float32))
        mean, std = self.data.feature_stats()
        self.motion_args = {
            "audio_dim": int(self.data.audio.shape[1]), "vocab_size": VOCAB_SIZE,
            "num_vertices": int(self.data.neutral.shape[0]), "lip_vertices": self.data.articulation_ids.cpu(),
            "expression_basis": self.data.basis.cpu(), "feature_mean": mean.cpu(), "feature_std": std.cpu()}
        if cfg.motion.expression_radius > 0:  # the speaker's range of expression
            self.motion_args["expression_range"] = torch.as_tensor(np.asarray(self.ds.weights)[self.data.train_ids])
        if cfg.motion.closure_blend > 0:  # the speaker's closed lips (trainer/visemes.py)
            bilabial = [phone_to_id(p) for p in BILABIALS]
            pose, self.closure_info = closure_pose_of(self.ds.neutral, self.ds.residuals, self.ds.phone_tokens,
                                                      self.data.train_ids, self.ds.articulation_ids, bilabial,
                                                      project=self.ds.project)
            self.motion_args.update(closure_pose=torch.as_tensor(pose), closure_tokens=torch.tensor(bilabial))
        with torch.random.fork_rng():  # the same initial weights whatever Stage 1 consumed
            torch.manual_seed(cfg.seed + 1)
            self.motion = MotionGenerator(cfg.motion, **self.motion_args).to(self.device)
        names = Avatar.PARAMS + (("follow_grid",) if self.avatar.follow_grid is not None else ())
        self.gopt = torch.optim.Adam(
            [{"params": [getattr(self.avatar, k)], "name": k, "lr": 0.0} for k in names], eps=1e-15)
        self.mopt = torch.optim.AdamW(self.motion.parameters(), lr=cfg.optim.lr_motion,
                                      weight_decay=cfg.optim.wd_motion)
        self.densifier = Densifier(cfg.densify, self.extent, len(self.avatar), self.device)
        self.history: list[dict] = []
        if ckpt is not None:
            if "motion" in ckpt:
                self.motion.load_state_dict(ckpt["motion"])
                self.mopt.load_state_dict(ckpt["mopt"])
            self.gopt.load_state_dict(_with_new_groups(ckpt["gopt"], self.gopt))
            self.densifier.load_state_dict({k: v.to(self.device) for k, v in ckpt["densifier"].items()})
            self.rng.bit_generator.state = ckpt["rng"]["numpy"]
            torch.set_rng_state(ckpt["rng"]["torch"])
            if init_from is not None:
                # Stage 2 draws its frames from this run's seed, not from the Stage 1 run's state:
                # variants of one Stage 1 with different --seed differ in their sampling order too
                # (the ablation's seed spread), and one seed repeats exactly.
                self.rng = np.random.default_rng([cfg.seed, 2])
                torch.manual_seed(cfg.seed + 2)
                self._copy_history(Path(init_from).parent / "metrics.jsonl")
            self.history = self._read_history(self.step)
        else:  # a fresh run in a used folder (e.g. killed before its first checkpoint) starts a fresh log
            self._read_history(0)
        rasterize.use_compiled_kernels(cfg.compile, cfg.speed.shape_buckets)

    # -- bookkeeping -------------------------------------------------------------------------
    def _provenance(self, ckpt: dict | None, made_by: dict | None, init_from) -> dict:
        """What made this run: its command (and the commands that resumed it), the dataset's
        manifest checksum and command, the wall seconds trained so far (`seconds`, added to by run()).
        A resumed run keeps the provenance of its checkpoint."""
        kept = (ckpt or {}).get("provenance") if init_from is None else None
        if kept is not None:
            return {**kept, "resumed": [*kept.get("resumed", []), *([made_by] if made_by else [])]}
        manifest = self.ds.root / "dataset.json"
        return {"run": made_by, "seconds": 0.0, "init_from": str(init_from) if init_from else None,
                "dataset": {"path": str(self.ds.root.resolve()), "manifest_sha256": sha256_file(manifest),
                            "made_by": self.ds.manifest.get("made_by")}}

    def _extent(self) -> float:
        with torch.no_grad():
            t = int(self.data.train_ids[0])
            pts = self.avatar.posed(self.data.poses[t])["means"]
            return float((pts - pts.mean(0)).norm(dim=-1).quantile(0.95))

    def _follow_field_box(self, cell: float) -> tuple[tuple[float, float, float, float], float]:
        """The follow field over the whole frame, in x / z and y / z of the reference camera, and
        its node spacing: `cell` of the frame's width."""
        ds = self.ds
        box = (-ds.cx / ds.fx, -ds.cy / ds.fy, (ds.size - 1 - ds.cx) / ds.fx, (ds.size - 1 - ds.cy) / ds.fy)
        return box, cell * ds.size / ds.fx

    def _copy_history(self, source: Path) -> None:
        """Start this run's log from the source run's (cut back to this step by _read_history)."""
        if source.exists():
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.out / "metrics.jsonl", source.read_text())

    def _read_history(self, upto: int) -> list[dict]:
        path = self.out / "metrics.jsonl"
        if not path.exists():
            return []
        rows = []
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut short by a killed run (it is redone)
                continue
        rows = [r for r in rows if r["step"] <= upto]
        atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in rows))
        return rows

    def _set_learning_rates(self) -> None:
        cfg, o = self.cfg, self.cfg.optim
        frac = self.step / max(1, cfg.total_steps)
        scale = o.joint_gaussian_lr_scale if self.step >= cfg.canonical_steps else 1.0
        for group in self.gopt.param_groups:
            lr = getattr(o, _LR_KEYS[group["name"]])
            if group["name"] == "means":
                lr = lr * self.extent * (0.01 ** frac)
            elif group["name"] == "sh_rest":
                lr = lr / 20.0
            group["lr"] = lr * scale

    def state(self) -> dict:
        a = self.avatar
        return {
            "step": self.step, "config": to_dict(self.cfg), "dataset": str(self.ds.root.resolve()),
            "dataset_info": {"n_frames": self.ds.n_frames, "size": self.ds.size, "fps": self.ds.fps,
                             "intrinsics": self.ds.manifest["intrinsics"], "feature": self.ds.manifest["feature"],
                             "split": self.ds.split},
            "resolution": self.data.res, "extent": self.extent, "perceptual": self.perceptual,
            "seed_info": self.seed_info, "torso": self.torso.cpu(), "head_pose": self.data.poses.cpu(),
            "avatar": a.arguments(),
            "motion": self.motion.state_dict(), "motion_args": self.motion_args,
            "motion_config": to_dict(self.cfg.motion),
            "gopt": self.gopt.state_dict(), "mopt": self.mopt.state_dict(),
            "densifier": self.densifier.state_dict(),
            "rng": {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state()},
            "provenance": self.provenance,
        }

    # -- the model's frames ------------------------------------------------------------------
    def render_frame(self, t: int, deform: torch.Tensor | None, data: TrainingData | None = None,
                     region: tuple[int, int, int, int] | None = None):
        """-> (composited image [R, R, 3], render output) of frame t with mesh motion `deform`, at
        the size of `data` (default self.data), only the sub-tiles of `region` if given."""
        d = data or self.data
        posed = self.avatar.posed(d.poses[t], deform, self.torso[t])
        bg = torch.zeros(3, device=self.device)
        out = render(**posed, camera=d.camera, background=bg, region=region,
                     shape_buckets=self.cfg.speed.shape_buckets)
        img = out.image + (1.0 - out.alpha)[..., None] * d.plate
        return img, out

    def predicted_motion(self, frames: np.ndarray, lo: int, hi: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Motion generator on windows around `frames`, inputs clamped to [lo, hi):
        -> deform [B, V, 3], gate [B]."""
        w = self.cfg.window
        audio, ph, blink = self.data.windows(frames, w, lo, hi)
        was = self.motion.training
        self.motion.eval()  # as exported: no dropout
        try:
            deform, gate = self.motion(audio, ph, blink)
        finally:
            self.motion.train(was)
        return deform[:, w], gate[:, w]

    def torso_refine_steps(self) -> set[int]:
        """The steps after which the torso track and the head poses are refined on the avatar's
        renders: `torso_refine` evenly spaced in Stage 1, `torso_refine_joint` in Stage 2."""
        cfg = self.cfg

        def evenly(start: int, steps: int, n: int) -> set[int]:  # n steps inside (start, start + steps)
            return {start + steps * i // (n + 1) for i in range(1, n + 1)} - {start}

        return (evenly(0, cfg.canonical_steps, cfg.torso_refine)
                | evenly(cfg.canonical_steps, cfg.joint_steps, cfg.torso_refine_joint))

    def _set_poses(self, poses: np.ndarray) -> None:
        """The head poses [T, 4, 4] every later render and the lip landmark loss use (both sizes)."""
        for d in (self.data, self.coarse):
            if d is not None:
                d.poses = torch.as_tensor(poses, dtype=torch.float32, device=self.device)

    @torch.no_grad()
    def refine_tracks(self) -> list[str]:
        """Move every frame's torso by the affine warp that brings the avatar's render of it (the
        tracked face motion) onto the real frame below the chin (trainer/torso.py), and its head pose
        by the rigid motion of the similarity that brings the render's head onto it
        (trainer/head_track.py, `head_refine`); one render per frame serves both -> log lines.
        The torso is left alone when its track is the identity (it does not follow the frames)."""
        d, ds = self.data, self.ds
        track = self.torso.cpu().numpy()
        torso = not np.allclose(track, identity_track(len(track)))
        rows = np.asarray(ds.landmarks)[:, :, 1] * d.res / ds.size  # [T, L] landmark rows at the render size
        y0 = band_start(rows[:, CHIN], d.res)
        lines = []
        if not torso:
            lines.append("the torso does not follow the frames: nothing to refine there")
        elif y0 is None:
            lines.append("no torso below the chin: nothing to refine there")
            torso = False
        head = self.cfg.head_refine
        if not (torso or head):
            return lines
        from tqdm import tqdm

        torso_warps, head_warps = [], []
        for t in tqdm(range(ds.n_frames), desc="tracks", leave=False, disable=not self.progress, file=sys.stderr,
                      dynamic_ncols=True):
            img, _ = self.render_frame(t, d.residuals[t])
            grey = img.clamp(0, 1).mean(-1).cpu().numpy()
            real = d.frame(t).mean(-1).cpu().numpy()
            person, face = resize_square(ds.mask("person", t), d.res), resize_square(ds.mask("face", t), d.res)
            if torso:
                torso_warps.append(residual_warp(real, grey, refine_mask(person, face, y0)))
            if head:
                head_warps.append(residual_warp(real, grey, head_mask(person, face, y0, rows[t, SUBNASALE])))
        k = intrinsics(d.camera)
        if torso:
            warps = np.stack(torso_warps)
            self.torso = torch.as_tensor(corrected_track(track, warps, k), device=self.device)
            moved = np.abs(warps[:, :, 2]).max(-1)  # the warps' translations (their larger axis)
            lines.append(f"torso refined on the avatar's renders at step {self.step}: residual translation median "
                         f"{np.median(moved):.2f} px, 95th percentile {np.percentile(moved, 95):.2f} px")
        if head:
            warps = np.stack(head_warps)
            centre = np.asarray(ds.neutral, np.float64)[:N_MESH].mean(0)
            self._set_poses(corrected_poses(d.poses.cpu().numpy(), warps, k, centre))
            moved = np.array([centre_shift(w, d.res) for w in warps])
            lines.append(f"head poses refined on the avatar's renders at step {self.step}: residual shift of the "
                         f"frame centre median {np.median(moved):.2f} px, "
                         f"95th percentile {np.percentile(moved, 95):.2f} px")
        return lines

    # -- one step ----------------------------------------------------------------------------
    def motion_losses(self, batch: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """The Stage 2 motion terms on training frames `batch` [B]: -> (deform [B, V, 3], weighted
        sum, {term: value}). Each frame counts with its closure weight (`closure_frame_weights`)."""
        lc, d, w = self.cfg.loss, self.data, self.cfg.window
        lo, hi = int(d.train_ids[0]), int(d.train_ids[-1]) + 1
        audio, ph, blink = d.windows(batch, w, lo, hi)
        deform_all, _ = self.motion(audio, ph, blink)
        deform_b = deform_all[:, w]
        idx = torch.as_tensor(batch, device=self.device)
        wts, tracked = self.closure_weights[idx], d.residuals[idx]
        lips = d.neutral[d.lip_ids] + deform_b[:, d.lip_ids]
        cam = d.camera
        lm = lip_landmark_loss(lips, d.poses[idx], cam.fx, cam.fy, cam.cx, cam.cy, d.lips[idx], d.res, wts)
        mesh = weighted_mean((deform_b - tracked).norm(dim=-1).mean(1), wts) * 100.0
        gap = lip_gap_loss(deform_b, tracked, wts)
        total = lc.landmark_weight * lm + lc.mesh_weight * mesh + lc.lip_gap_weight * gap
        terms = {"landmark": lm.item(), "mesh": mesh.item(), "lip_gap": gap.item()}
        # each branch of the gated LFM alone (the decoder at g = 1 / g = 0) against the tracked lips
        branches = (("phoneme_branch", lc.phoneme_branch_weight, lambda: self.motion.phoneme_branch(ph)),
                    ("audio_branch", lc.audio_branch_weight, lambda: self.motion.audio_branch(audio)))
        for name, weight, branch in branches:
            alone = branch() if weight > 0 else None
            if alone is not None:
                term = weighted_mean((alone[:, w] - tracked[:, d.articulation_ids]).norm(dim=-1).mean(1), wts) * 100.0
                total = total + weight * term
                terms[name] = term.item()
        return deform_b, total, terms

    def train_step(self) -> dict:
        cfg, lc, d = self.cfg, self.cfg.loss, self.data
        joint = self.step >= cfg.canonical_steps
        self._set_learning_rates()
        t = int(self.rng.choice(d.train_ids, p=self.frame_draw))
        logs = {}
        extra = torch.zeros((), device=self.device)
        if joint:
            batch = np.concatenate([[t], self.rng.choice(d.train_ids, lc.motion_batch - 1)])
            deform_b, extra, terms = self.motion_losses(batch)
            deform = deform_b[0]
            logs.update(terms)
            # A share of Stage 2's image steps renders the tracked deformation, as Stage 1 does: the
            # Gaussians stay true to the tracked geometry (closed lips render closed), while the motion
            # generator learns on those steps from its geometric terms alone.
            if lc.tracked_render_share > 0:
                tracked = bool(self.rng.random() < lc.tracked_render_share)
                deform = d.residuals[t] if tracked else deform
                logs["tracked_render"] = int(tracked)
        else:
            deform = d.residuals[t]
        sp = cfg.speed
        if not joint and self.coarse is not None and self.step < sp.coarse_steps:
            d = self.coarse  # Stage 1's image terms only: the motion terms above keep self.data
        region = face_region(d, t, deform, sp.face_margin) if joint and sp.face_region else None
        img, out = self.render_frame(t, deform, d, region)
        gt, mask, alpha_img, share = d.frame(t), d.person_mask(t), out.alpha, 1.0
        mouth = 0.0  # on the full-size images: the mouth is inside any face region
        if lc.mouth_weight > 0:
            mouth = lc.mouth_weight * mouth_l1(img, gt, d.lips[t], lc.mouth_margin)
        if region is not None:
            (img, gt, mask, alpha_img), share = crop_to_region([img, gt, mask, alpha_img], region, d.res)
        image = (1 - lc.ssim_weight) * l1(img, gt) + lc.ssim_weight * dssim(img, gt)
        if self.lpips is not None and lc.lpips_weight > 0:
            image = image + lc.lpips_weight * self.lpips(img, gt)
        image = share * image + mouth
        alpha = share * l1(alpha_img, mask)
        loss = image + lc.alpha_weight * alpha + extra
        self.gopt.zero_grad(set_to_none=True)
        self.mopt.zero_grad(set_to_none=True)
        loss.backward()
        if self.step <= cfg.densify.stop and out.means2d.grad is not None:
            self.densifier.accumulate(out.means2d.grad, out.radii, d.res, d.res)
        self.gopt.step()
        if joint:
            self.mopt.step()
        self.step += 1
        done = self.densifier.maybe_step(self.step, self.avatar, self.gopt)
        logs.update(step=self.step, stage=2 if joint else 1, loss=loss.item(), image=image.item(),
                    alpha=alpha.item(), psnr=psnr(img.detach(), gt), gaussians=len(self.avatar))
        if done:
            logs["densify"] = done
        return logs

    # -- outputs -----------------------------------------------------------------------------
    @torch.no_grad()
    def preview(self) -> float:
        """Write preview/step_N.png (a train and a test frame) and loss.png; -> test-frame PSNR."""
        d = self.data
        tr, te = int(d.train_ids[len(d.train_ids) // 2]), int(d.test_ids[len(d.test_ids) // 2])
        rows = []
        test_psnr = 0.0
        for t, ids in ((tr, d.train_ids), (te, d.test_ids)):
            if self.step > self.cfg.canonical_steps:
                deform = self.predicted_motion(np.array([t]), int(ids[0]), int(ids[-1]) + 1)[0][0]
            else:
                deform = d.residuals[t]
            img, _ = self.render_frame(t, deform)
            rows.append((d.frame(t).cpu().numpy(), img.clamp(0, 1).cpu().numpy()))
            test_psnr = psnr(img.clamp(0, 1), d.frame(t))
        strip = comparison_strip(rows)
        write_png(self.out / "preview" / f"step_{self.step:06d}.png", strip)
        write_png(self.out / "preview" / "latest.png", strip)
        plot_losses(self.history, self.out / "loss.png")
        return test_psnr

    def save(self) -> None:
        save_checkpoint(self.out / FILENAME, self.state())

    def run(self, max_steps: int | None = None) -> dict:
        """Train to the configured total (or `max_steps` more steps); -> the last log row."""
        from tqdm import tqdm

        cfg = self.cfg
        self.out.mkdir(parents=True, exist_ok=True)
        for folder in (self.out, self.out / "preview"):  # temporary files of a run killed mid-write
            remove_leftovers(folder)
        self._write_config()
        if self.perceptual == "d-ssim":
            print("pdgs-train: perceptual term: D-SSIM (no --lpips-weights given)", file=sys.stderr)
        refine_at = self.torso_refine_steps()
        end = cfg.total_steps if max_steps is None else min(cfg.total_steps, self.step + max_steps)
        bar = tqdm(total=cfg.total_steps, initial=self.step, disable=not self.progress, file=sys.stderr,
                   desc="train", dynamic_ncols=True)
        last = {}
        log = open(self.out / "metrics.jsonl", "a")
        start = time.perf_counter()
        trained_before = float(self.provenance["seconds"])
        try:
            while self.step < end:
                row = self.train_step()
                if self.step in refine_at:
                    for line in self.refine_tracks():
                        bar.write(f"pdgs-train: {line}", file=sys.stderr)
                bar.update(1)
                bar.set_postfix(stage=row["stage"], loss=f"{row['loss']:.4f}", psnr=f"{row['psnr']:.2f}",
                                n=row["gaussians"])
                if self.step % cfg.preview_every == 0 or self.step == cfg.total_steps:
                    row["test_psnr"] = self.preview()
                if self.step % cfg.log_every == 0 or "test_psnr" in row or "densify" in row or self.step == end:
                    row["seconds"] = time.perf_counter() - start
                    self.history.append(row)
                    log.write(json.dumps(row) + "\n")
                    log.flush()
                if self.step % cfg.checkpoint_every == 0 or self.step == end:
                    self.provenance["seconds"] = trained_before + time.perf_counter() - start
                    self.save()
                if self.step == cfg.canonical_steps:  # kept: Stage 2 variants start from it
                    save_checkpoint(self.out / STAGE1_FILENAME, self.state())
                last = row
        finally:
            log.close()
            bar.close()
        plot_losses(self.history, self.out / "loss.png")
        self._write_config()
        return last

    def _write_config(self) -> None:
        """RUN/config.json: the resolved settings (`pdgs-train --config` replays them) and the provenance."""
        atomic_write_text(self.out / "config.json", json.dumps(
            {"config": to_dict(self.cfg), "perceptual": self.perceptual, "device": str(self.device),
             "provenance": self.provenance}, indent=2))
