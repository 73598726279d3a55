"""Training configuration: one frozen dataclass per subsystem, composed, with named presets.
Field comments are the documentation (docs/training.md); unknown keys are errors. Torch-free, so that
`pdgs-train --help` works on an install without the trainer's extra."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from pdgs.mouth_box import MOUTH_MARGIN


# The class defaults are 3DGS's own schedule; the presets set theirs (TrainConfig.densify, PRESETS).
@dataclass(frozen=True)
class DensifyConfig:
    start: int = 500  # first step that densifies
    stop: int = 15_000  # last step that densifies
    interval: int = 100  # steps between densifications
    opacity_reset_interval: int = 3000  # steps between opacity resets (0: never)
    grad_threshold: float = 0.0002  # mean screen-space gradient (NDC units, as 3DGS) to densify
    percent_dense: float = 0.01  # clone below, split above this fraction of the scene extent
    min_opacity: float = 0.005  # prune below
    max_screen_radius: float = 0.0  # prune above this many pixels (0: off)
    max_world_scale: float = 0.1  # prune above this fraction of the extent
    budget: int = 50_000  # never more Gaussians than this


FUSIONS = ("gated", "concat", "none")


# The class defaults leave each generalisation feature off: that is what a config saved before the
# setting existed means (config.from_dict fills a missing key from here). The method's values are
# TrainConfig.motion's below, which every preset uses.
@dataclass(frozen=True)
class MotionConfig:
    hidden: int = 128  # H: audio context size, and the gate's size
    phoneme_dim: int = 64  # size of the phoneme embedding e_t
    expression_hidden: int = 64  # hidden size of the expression stream
    fusion: str = "gated"  # gated (the LFM) | concat | none (audio only)
    # Generalising to new speech (docs/training.md "Keeping closures"); training only, the export is the same:
    audio_dropout: float = 0.0  # share of training windows with the audio context h zeroed (phonemes alone)
    expression_on_lips: bool = True  # False: D_exp leaves the articulation vertices to D_lip
    expression_augment: float = 0.0  # strength of voice_offsets on the expression stream's features alone
    # > 0: the expression weights' radius (in the tracked weights' standard deviations) is capped at
    # this quantile of the tracked training frames' radii (no face further from rest than the speaker's)
    expression_radius: float = 0.0
    closure_blend: float = 0.0  # /p b m/ frames blend the lips towards the speaker's closed lips (closure_weights)
    # Live playback: at most this many future frames seen by every stream (None: symmetric windows) ...
    lookahead: int | None = None
    # ... and by the phoneme stream (None: as `lookahead`); shorter than the audio's, so that the
    # live phones' commit delay overlaps the audio lookahead instead of adding to it
    phoneme_lookahead: int | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.closure_blend <= 1.0:
            raise ValueError("closure_blend must be in [0, 1]")
        if not 0.0 <= self.expression_radius <= 1.0:
            raise ValueError("expression_radius must be a quantile in (0, 1], or 0 (off)")
        if self.expression_augment < 0:
            raise ValueError("expression_augment must be >= 0")
        if not 0.0 <= self.audio_dropout < 1.0:
            raise ValueError("audio_dropout must be in [0, 1)")
        if self.lookahead is not None and self.lookahead < 1:
            raise ValueError("lookahead must be >= 1 frame (the closure blend looks one frame ahead)")
        if self.phoneme_lookahead is not None and (
                self.phoneme_lookahead < 1 or (self.lookahead is not None and self.phoneme_lookahead > self.lookahead)):
            raise ValueError("phoneme_lookahead must be >= 1 frame and at most the lookahead")
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS}, got {self.fusion!r}")


def check_draw_settings(blink_share: float, lip_share: float) -> None:
    """The frame draws' shares (LossConfig's), or a ValueError naming the `loss.` setting: in [0, 1)."""
    for name, share in (("blink_frame_share", blink_share), ("closed_lip_frame_share", lip_share)):
        if not 0.0 <= share < 1.0:
            raise ValueError(f"loss.{name} must lie in [0, 1), got {share}")


@dataclass(frozen=True)
class SeedConfig:
    face_per_triangle: int = 6  # Gaussians sampled on each proxy-mesh triangle
    mouth_points: int = 600  # Gaussians inside the mouth (teeth, tongue), skinned to the inner-lip strip
    lip_per_triangle: int = 6  # extra Gaussians on each triangle touching a lip point (lips that meet)
    lip_edge_points: int = 4  # Gaussians along each of the 20 edges of the inner-lip ring (lip margins)
    rigid_points: int = 4000  # random Gaussians around the head (hair, ears), rigid with the head
    static_points: int = 3000  # random Gaussians over the torso and neck, fixed in camera space
    sh_degree: int = 1  # spherical harmonics degree of the colours


@dataclass(frozen=True)
class LossConfig:
    ssim_weight: float = 0.2  # lambda of (1 - lambda) L1 + lambda D-SSIM (the 3DGS image loss)
    lpips_weight: float = 0.0  # weight of LPIPS when --lpips-weights is given (replaces nothing)
    landmark_weight: float = 0.5  # lip landmark loss: mean lip reprojection error / image size
    mesh_weight: float = 1.0  # tracked-mesh loss: mean |D_total - tracked residual| in cm
    alpha_weight: float = 0.05  # L1 of rendered opacity against the person mask (no floaters)
    # Closures (docs/training.md "Keeping closures"): the motion losses weigh each frame by
    # 1 + closure_bilabial_weight on /p b m/ frames (+-1 frame) + closure_pause_weight on SIL / SP
    closure_bilabial_weight: float = 4.0  # extra weight of /p b m/ frames in the motion losses
    closure_pause_weight: float = 1.0  # extra weight of pause (SIL / SP) frames in the motion losses
    lip_gap_weight: float = 2.0  # inner-lip gap term: upper-minus-lower lip offsets vs tracked, cm
    phoneme_branch_weight: float = 0.5  # the phoneme branch alone (gated LFM) vs the tracked lips, cm
    # the audio branch alone (gated LFM, g = 0) vs the tracked lips, cm: the audio context learns to
    # give the lips by itself too, so that the gate chooses between two streams that both work
    audio_branch_weight: float = 0.5
    motion_batch: int = 16  # frames per step for the landmark and mesh losses (no rendering)
    mouth_weight: float = 1.0  # extra L1 weight on the box around the frame's lip landmarks (sharp lips; 0: off)
    # The share of Stage 2 steps whose image loss renders the tracked deformation instead of the
    # predicted one (docs/training.md "Keeping closures"): 0 is the paper's joint training.
    tracked_render_share: float = 0.5
    mouth_margin: float = MOUTH_MARGIN  # that box's margin on each side, a fraction of the mouth width (pdgs.mouth_box)
    # The image loss's draws of the closed-eye frames (blink >= pdgs.lids.BLINK_CLOSED) and of the
    # closed-lip frames (tracked lip gap under 0.06 of the mouth width, as pdgs-eval counts a closure):
    # each group is drawn as often as makes it this share of the image steps, or as often as the rest
    # where the speaker's own share is higher (trainer/losses.py share_weights), so that one setting
    # serves speakers who blink or close the lips more or less often; 0: uniform draws.
    blink_frame_share: float = 0.19
    closed_lip_frame_share: float = 0.30

    def __post_init__(self) -> None:
        check_draw_settings(self.blink_frame_share, self.closed_lip_frame_share)


@dataclass(frozen=True)
class OptimConfig:
    lr_means: float = 1.6e-4  # times the scene extent, decayed 100x over the run (3DGS)
    lr_scales: float = 5e-3
    lr_quats: float = 1e-3
    lr_opacity: float = 5e-2
    lr_sh: float = 2.5e-3  # degree 0; the higher degrees use a twentieth
    lr_motion: float = 1e-3  # AdamW on the motion generator
    wd_motion: float = 0.01  # ... its decoupled weight decay (0.01: AdamW's default)
    # the static Gaussians' follow weights (how far the neck and collar move with the head); 0: the
    # torso does not follow the head (it still moves with its own measured track, torso_track)
    lr_follow: float = 1e-2
    # ... learned as a smooth field over the image plane (trainer/avatar.py) with nodes this far apart,
    # a fraction of the frame's width (8 px at 256); 0: a weight per Gaussian, each on its own (the
    # collar then tears at large torso motion: Gaussians that follow the head scattered among ones that do not)
    follow_cell: float = 0.03
    joint_gaussian_lr_scale: float = 0.3  # Gaussian learning rates during Stage 2, relative

    def __post_init__(self) -> None:
        if self.wd_motion < 0:
            raise ValueError("wd_motion must be >= 0")


@dataclass(frozen=True)
class SpeedConfig:
    """How a step is made cheaper (docs/training.md, "Speed"). The defaults are the original
    schedule (and what a checkpoint without this section resumes with); the quick preset sets them."""
    shape_buckets: bool = False  # rasterizer chunks >= 2 sub-tiles, lists >= 8: no recompiles as N changes
    coarse_steps: int = 0  # the first Stage 1 steps render and compare at a coarse size (coarse_scale)
    coarse_scale: float = 0.5  # their frame size relative to `resolution` (camera and targets resized)
    face_region: bool = False  # Stage 2 renders and scores only the sub-tiles around the face mesh
    face_margin: float = 0.1  # margin around the projected face mesh, a fraction of the frame size
    threads: int = 0  # torch intra-op threads (0: torch's default, one per core)


@dataclass(frozen=True)
class TrainConfig:
    preset: str = "quick"
    resolution: int = 256  # rendered and compared frame size (the dataset's frames are resized)
    canonical_steps: int = 2000  # Stage 1: the canonical avatar with the tracked face motion
    joint_steps: int = 2000  # Stage 2: the motion generator trained jointly with the Gaussians
    window: int = 16  # frames of context on each side of a frame fed to the motion generator
    seed: int = 0
    compile: bool = True  # torch.compile the rasterizer's per-chunk kernels (CPU: a quick run 1.16x)
    log_every: int = 10  # steps between metrics lines
    preview_every: int = 250  # steps between preview images
    checkpoint_every: int = 250  # steps between checkpoints
    seeding: SeedConfig = field(default_factory=SeedConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    densify: DensifyConfig = field(default_factory=lambda: DensifyConfig(
        start=300, stop=1800, interval=100, opacity_reset_interval=0, budget=30_000))
    # The method's motion generator (docs/training.md "The method"): the speaker's closed lips on
    # /p b m/ frames (closure_blend), the lips left to the articulation stream (expression_on_lips),
    # the expression stream hearing other voices in training (expression_augment) and kept within
    # the speaker's range (expression_radius), the audio context unheard in 30 % of the training
    # windows (audio_dropout) so that the gate learns when to trust the phonemes.
    motion: MotionConfig = field(default_factory=lambda: MotionConfig(
        closure_blend=1.0, expression_augment=1.0, expression_on_lips=False, expression_radius=0.99,
        audio_dropout=0.3))
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    # The static Gaussians follow the torso's own motion, measured on the frames (trainer/torso.py),
    # each by 1 - its follow weight; the bundle's tracks.npz carries it to the player.
    torso_track: bool = True
    # Times Stage 1 re-measures that motion on the avatar's own renders, at evenly spaced steps
    # (canonical_steps x i / (n + 1)): the affine warp from each frame's render onto the real frame,
    # below the chin and outside the face (trainer/torso.py "refined on the avatar's own renders";
    # docs/training.md has the measurements). 0: the track of the frames alone.
    torso_refine: int = 2
    # Times Stage 2 does the same, at canonical_steps + joint_steps x i / (n + 1): the finished
    # avatar's torso is still off its track by what the Gaussians learnt around the last pass.
    torso_refine_joint: int = 2
    # The same passes also re-measure each frame's head pose on the render (trainer/head_track.py):
    # the rigid motion of the head's pixel similarity onto the real frame, over the head above the
    # subnasale, outline and hair included (the mouth and jaw move with the articulation).
    head_refine: bool = True

    @property
    def total_steps(self) -> int:
        return self.canonical_steps + self.joint_steps


# `pdgs-train --live`: the motion model of a live bundle. Chosen from docs/live.md's table (the Obama
# clip, quick preset): lookahead 4 with the phoneme stream at 2 closed 12 of 13 /p b m/ of new
# speech (symmetric 13, L8 11, L4 9, L2 7) at 209 ms p95 behind the speech (0.1 s phones).
LIVE_LOOKAHEAD, LIVE_PHONEME_LOOKAHEAD = 4, 2

PRESETS = {
    # The default: a 30 s clip at 256 px on a 2-core CPU in about 18 min (README, docs/training.md "Speed").
    # Exact speed-ups only (the same images and gradients up to summation order).
    "quick": TrainConfig(speed=SpeedConfig(shape_buckets=True)),
    # The quick preset with the approximate ones too: half size for the first 1000 Stage 1 steps,
    # Stage 2 on the face region (docs/training.md "Speed": faster, and a little lower test PSNR).
    "quick-fast": TrainConfig(preset="quick-fast", speed=SpeedConfig(shape_buckets=True, coarse_steps=1000,
                                                                     face_region=True)),
    # A GPU (docs/training.md "Presets"): 512x512 (a dataset prepared with --size 512), SH degree 3,
    # 5x the quick schedule and about 3x its Gaussians; no torch.compile (CUDA runs eager).
    "standard": TrainConfig(
        preset="standard", resolution=512, canonical_steps=10_000, joint_steps=10_000, compile=False,
        preview_every=1000, checkpoint_every=1000,
        seeding=SeedConfig(face_per_triangle=12, mouth_points=2000, rigid_points=12_000, static_points=6000,
                           sh_degree=3),
        densify=DensifyConfig(start=500, stop=8000, interval=100, opacity_reset_interval=3000, budget=100_000)),
    # The paper: 512x512, 30k canonical + 100k joint iterations, on a GPU.
    "paper": TrainConfig(
        preset="paper", resolution=512, canonical_steps=30_000, joint_steps=100_000, compile=False,
        preview_every=2000, checkpoint_every=2000,
        seeding=SeedConfig(face_per_triangle=16, mouth_points=3000, rigid_points=20_000,
                           static_points=10_000, sh_degree=3),
        densify=DensifyConfig(start=500, stop=15_000, interval=100, opacity_reset_interval=3000,
                              budget=100_000)),
}


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def differences(cfg: TrainConfig, other: TrainConfig) -> list[str]:
    """The settings in which cfg differs from other, as "motion.lookahead=4 (not None)", in field order."""
    def flat(d, head=""):
        for k, v in d.items():
            yield from flat(v, f"{head}{k}.") if isinstance(v, dict) else [(head + k, v)]
    theirs = dict(flat(to_dict(other)))
    return [f"{k}={v} (not {theirs[k]})" for k, v in flat(to_dict(cfg)) if theirs[k] != v]


SECTIONS = {"seeding": SeedConfig, "loss": LossConfig, "optim": OptimConfig, "densify": DensifyConfig,
            "motion": MotionConfig, "speed": SpeedConfig}


def from_dict(d: dict, lenient: bool = False) -> TrainConfig:
    """Inverse of to_dict. Unknown keys are errors (`--config`, `--resume`: a run is replayed as
    written or not at all); keys missing take today's default. lenient: unknown keys are dropped
    instead (`pdgs-export` of a run of an older version; `dropped_keys` names them)."""
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(d) - known)
    kwargs = {}
    for k, v in d.items():
        if k in SECTIONS:
            fields = {f.name for f in dataclasses.fields(SECTIONS[k])}
            unknown += [f"{k}.{n}" for n in sorted(set(v) - fields)]
            v = SECTIONS[k](**{n: x for n, x in v.items() if n in fields})
        if k in known:
            kwargs[k] = v
    if unknown and not lenient:
        raise ValueError(f"unknown training config keys: {', '.join(unknown)}")
    return TrainConfig(**kwargs)


def dropped_keys(d: dict) -> list[str]:
    """The settings of a config dict that today's TrainConfig no longer has ("loss.gate_weight", ...)."""
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    out = sorted(set(d) - known)
    for k, cls in SECTIONS.items():
        fields = {f.name for f in dataclasses.fields(cls)}
        out += [f"{k}.{n}" for n in sorted(set(d.get(k, {})) - fields)]
    return out


def with_overrides(cfg: TrainConfig, **changes) -> TrainConfig:
    """Replace top-level fields and `motion.fusion` style dotted keys."""
    top, nested = {}, {}
    for k, v in changes.items():
        if v is None:
            continue
        if "." in k:
            head, tail = k.split(".", 1)
            nested.setdefault(head, {})[tail] = v
        else:
            top[k] = v
    for head, fields in nested.items():
        top[head] = dataclasses.replace(getattr(cfg, head), **fields)
    return dataclasses.replace(cfg, **top)


def parse_setting(text: str) -> tuple[str, object]:
    """'loss.mouth_weight=1.5' -> ('loss.mouth_weight', 1.5): the value as JSON (numbers, true /
    false) where it parses, else the text; the key checked against TrainConfig's fields."""
    import json

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ValueError(f"{text!r} is not KEY=VALUE")
    head, _, tail = key.partition(".")
    top = {f.name: f for f in dataclasses.fields(TrainConfig)}
    if head not in top:
        raise ValueError(f"{key!r}: no such setting (TrainConfig has {', '.join(sorted(top))})")
    if tail:
        sub = getattr(TrainConfig(), head)
        names = {f.name for f in dataclasses.fields(sub)} if dataclasses.is_dataclass(sub) else set()
        if tail not in names:
            raise ValueError(f"{key!r}: no such setting ({head} has {', '.join(sorted(names)) or 'no fields'})")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value
