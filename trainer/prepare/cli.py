"""`pdgs-prepare`: a talking-head video (plus optional audio and transcript) to a training dataset."""

from __future__ import annotations

import argparse
import sys

from pdgs.errors import exit_code_of
from pdgs.trainer.prepare.config import PrepareConfig


def build_parser() -> argparse.ArgumentParser:
    from pdgs.trainer.prepare.pipeline import STAGE_NAMES
    p = argparse.ArgumentParser(prog="pdgs-prepare", description=__doc__.split(":")[1].strip().capitalize()
                                + " Format: docs/dataset-format.md.")
    p.add_argument("video", help="the video of one person speaking (any format ffmpeg reads)")
    p.add_argument("--audio", help="the speech, when the video has none or it is elsewhere (WAV, FLAC, ...)")
    text = p.add_mutually_exclusive_group()
    text.add_argument("--transcript", help="a text file with what is said (forced alignment)")
    text.add_argument("--textgrid", help="a Praat TextGrid with a phone tier (e.g. Montreal Forced Aligner)")
    p.add_argument("--asr", choices=("whisper", "pocketsphinx"), default=None,
                   help="speech recognition for the words when there is no transcript (or it does not match):"
                        " whisper (default when installed) or pocketsphinx; pocketsphinx aligns the phones")
    p.add_argument("--asr-model", metavar="DIR", help="a faster-whisper model folder (e.g. a base.en conversion)"
                   " instead of the packaged tiny.en")
    p.add_argument("--out", required=True, help="the dataset folder to write")
    d = PrepareConfig()
    p.add_argument("--size", type=int, default=d.size, help="output frame side, pixels (%(default)s)")
    p.add_argument("--max-seconds", type=float, default=None, help="use only the first N seconds")
    p.add_argument("--crop", default=d.crop, metavar="auto|full|X,Y,SIZE",
                   help="auto: a square framing head and shoulders, placed from the face (default);"
                        " full: the largest centred square; X,Y,SIZE: your own square in upright"
                        " source pixels")
    p.add_argument("--fov", type=float, default=d.fov_deg, help="camera field of view, degrees (%(default)s)")
    p.add_argument("--max-gap", type=int, default=d.max_gap,
                   help="longest run of faceless frames to interpolate (default %(default)s)")
    p.add_argument("--basis", type=int, default=d.n_basis, help="expression blendshapes (%(default)s)")
    p.add_argument("--force", action="append", default=[], metavar="STAGE",
                   help=f"redo a stage even if up to date (repeatable; {', '.join(STAGE_NAMES)}, all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = argv
    return exit_code_of("pdgs-prepare", _run, args)


def _run(args: argparse.Namespace) -> int:
    import json

    from pdgs.provenance import record
    from pdgs.trainer.prepare.pipeline import prepare

    cfg = PrepareConfig(size=args.size, max_seconds=args.max_seconds, crop=args.crop, fov_deg=args.fov,
                        max_gap=args.max_gap, n_basis=args.basis, asr=args.asr, asr_model=args.asr_model)
    log = (lambda m: None) if args.quiet else None
    runner = prepare(args.video, args.out, cfg, audio=args.audio, transcript=args.transcript,
                     textgrid=args.textgrid, force=args.force, progress=not args.quiet, log=log,
                     made_by=record("pdgs-prepare", args.argv))
    manifest = json.loads((runner.out / "dataset.json").read_text())
    for w in manifest["warnings"]:
        print(f"pdgs-prepare: warning: {w}", file=sys.stderr)
    c = manifest["crop"]
    print(f"{runner.out}: {manifest['n_frames']} frames at {manifest['size']}x{manifest['size']} from the"
          f" {c['side']} px square at ({c['x0']}, {c['y0']}) ({c['mode']} crop), "
          f"ran {len(runner.ran)} stage(s), skipped {len(runner.skipped)}")
    return 0

if __name__ == "__main__":
    sys.exit(main())
