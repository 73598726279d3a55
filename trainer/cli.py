"""`pdgs-train DATASET --out RUN [--preset NAME] [--live] [--config RUN/config.json]`: train an avatar
on a dataset from pdgs-prepare (docs/training.md). The defaults are the method the shipped avatars
were made with; the run records its command, the code's commit and the resolved config."""

from __future__ import annotations

import argparse
import dataclasses

from pdgs.errors import PdgsError, exit_code_of
from pdgs.trainer.config import (
    FUSIONS,
    LIVE_LOOKAHEAD,
    LIVE_PHONEME_LOOKAHEAD,
    PRESETS,
    SpeedConfig,
    TrainConfig,
    from_dict,
    parse_setting,
    with_overrides,
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pdgs-train", description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="a dataset folder written by pdgs-prepare")
    ap.add_argument("--out", required=True, help="the run folder: checkpoint.pt, metrics.jsonl, preview/")
    ap.add_argument("--preset", choices=sorted(PRESETS),
                    help="quick (default): 256 px, 2000 + 2000 steps, a 30 s clip in about 18 min on 2 CPU cores;"
                         " quick-fast: quick with approximate speed-ups (a little lower PSNR); standard: a GPU,"
                         " 512 px (prepare with --size 512), 10k + 10k steps; paper: a GPU, 512 px, 30k + 100k steps")
    ap.add_argument("--config", metavar="RUN/config.json",
                    help="replay a run: its resolved settings instead of the preset's (other flags still apply)")
    ap.add_argument("--fusion", choices=FUSIONS, help="articulation-stream fusion (default gated, the LFM)")
    ap.add_argument("--lookahead", type=int, metavar="L",
                    help="a live bundle: the motion generator sees at most L future frames (40 ms each;"
                         " default: symmetric windows, 15 frames)")
    ap.add_argument("--live", action="store_true",
                    help=f"a bundle for live playback: --lookahead {LIVE_LOOKAHEAD} --phoneme-lookahead "
                         f"{LIVE_PHONEME_LOOKAHEAD} unless given (docs/live.md has the measurements)")
    ap.add_argument("--phoneme-lookahead", type=int, metavar="P",
                    help="with --lookahead: the phoneme stream sees at most P <= L future frames (the live "
                         "phones' delay then overlaps the audio lookahead; docs/live.md)")
    ap.add_argument("--device", help="torch device (default: cuda when available, else cpu)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    ap.add_argument("--init-from", metavar="CKPT",
                    help="start Stage 2 from this Stage 1 checkpoint (RUN/checkpoint_stage1.pt): ablations and"
                         " seed spreads on one canonical avatar (benchmarks/, eval/ablation.py)")
    ap.add_argument("--lpips-weights", nargs="+", metavar="FILE",
                    help="AlexNet + LPIPS linear weights (torchvision / lpips files); default: D-SSIM")
    ap.add_argument("--canonical-steps", type=int, help="override the preset's Stage 1 steps")
    ap.add_argument("--joint-steps", type=int, help="override the preset's Stage 2 steps")
    ap.add_argument("--resolution", type=int, help="override the training resolution")
    ap.add_argument("--seed", type=int, help="random seed (default 0)")
    ap.add_argument("--checkpoint-every", type=int, metavar="N",
                    help="steps between checkpoints (default: the preset's); a killed run resumes from the last")
    ap.add_argument("--no-compile", action="store_true", help="do not torch.compile the rasterizer")
    ap.add_argument("--original-schedule", action="store_true",
                    help="without the preset's speed settings (full size, full frames, no shape buckets)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="settings",
                    help="any setting of trainer/config.py, e.g. loss.mouth_weight=1 (repeatable; after the above)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = argv
    return exit_code_of("pdgs-train", _run, args, interrupted="interrupted; resume with --resume")


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """The run's settings from the parsed command line: the preset (or --config's), then the flags,
    then --set. What a bundle's recorded command resolves to (tests/trainer/test_provenance.py)."""
    import json
    from pathlib import Path

    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise PdgsError(f"--checkpoint-every must be at least 1, got {args.checkpoint_every}")
    if args.live and args.lookahead is None:
        args.lookahead = LIVE_LOOKAHEAD
        args.phoneme_lookahead = LIVE_PHONEME_LOOKAHEAD if args.phoneme_lookahead is None else args.phoneme_lookahead
    if args.lookahead is not None and args.lookahead < 1:
        raise PdgsError(f"--lookahead must be at least 1 frame, got {args.lookahead}")
    if args.phoneme_lookahead is not None and (args.lookahead is None or not 1 <= args.phoneme_lookahead
                                               <= args.lookahead):
        raise PdgsError("--phoneme-lookahead P needs --lookahead L and 1 <= P <= L")
    if args.config and args.preset:
        raise PdgsError("give --preset or --config, not both (a run's config holds its preset's settings)")
    base = PRESETS[args.preset or "quick"]
    if args.config:
        try:
            base = from_dict(json.loads(Path(args.config).read_text())["config"])
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise PdgsError(f"--config {args.config}: not a run's config.json ({exc})") from None
    cfg = with_overrides(base, canonical_steps=args.canonical_steps,
                         joint_steps=args.joint_steps, resolution=args.resolution, seed=args.seed,
                         checkpoint_every=args.checkpoint_every,
                         compile=False if args.no_compile else None,
                         **{"motion.fusion": args.fusion, "motion.lookahead": args.lookahead,
                            "motion.phoneme_lookahead": args.phoneme_lookahead})
    if args.lpips_weights:
        cfg = with_overrides(cfg, **{"loss.lpips_weight": cfg.loss.lpips_weight or 0.1})
    if args.original_schedule:
        cfg = dataclasses.replace(cfg, speed=SpeedConfig())
    try:
        cfg = with_overrides(cfg, **dict(parse_setting(s) for s in args.settings))
    except (TypeError, ValueError) as exc:
        raise PdgsError(f"--set: {exc}") from None
    return cfg


# The arguments that choose no setting; every other flag does (what resolve_config reads).
RUN_ARGUMENTS = ("dataset", "out", "device", "resume", "init_from", "quiet", "argv")


def settings_given(args: argparse.Namespace) -> bool:
    """Whether the command line gave any setting flag (so a --resume must check them against the run's):
    one whose value is not what the bare command (`DATASET --out RUN`) parses to."""
    bare = vars(build_parser().parse_args([args.dataset, "--out", args.out]))
    return any(v != bare[k] for k, v in vars(args).items() if k not in RUN_ARGUMENTS)


def _run(args: argparse.Namespace) -> int:
    import torch  # noqa: F401  (a clear message below when the trainer's extra is missing)

    from pdgs.provenance import record
    from pdgs.trainer.train import Trainer

    cfg = resolve_config(args)
    trainer = Trainer(args.dataset, args.out, cfg, device=args.device, lpips_weights=args.lpips_weights,
                      resume=args.resume, progress=not args.quiet, init_from=args.init_from,
                      made_by=record("pdgs-train", args.argv), settings_given=settings_given(args))
    last = trainer.run()
    print(f"pdgs-train: done: step {last.get('step')}, {last.get('gaussians')} Gaussians, "
          f"train PSNR {last.get('psnr', float('nan')):.2f} dB -> {args.out}")
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
