"""`pdgs-export RUN --out exported_models/NAME`: a training run -> a player bundle (docs/bundle-format.md).
The command line alone, torch-free, so that `--help` works on a player-only install; the export
itself is trainer/export.py."""

from __future__ import annotations

import argparse

from pdgs.errors import exit_code_of
from pdgs.trainer.rest_face import UPPER_FACE_GAIN, check_upper_face_gain


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pdgs-export", description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a run folder of pdgs-train (or its checkpoint.pt)")
    ap.add_argument("--out", required=True, help="the bundle folder, e.g. exported_models/NAME")
    ap.add_argument("--name", help="the avatar's name (default: the folder's name)")
    ap.add_argument("--upper-face-gain", type=float, default=UPPER_FACE_GAIN, metavar="G",
                    help="the share in [0, 1] of the motion model's eye, brow and forehead motion the player "
                         f"shows ({UPPER_FACE_GAIN}: nearest the real face on held-out speech; 1: all of it)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def go() -> None:
        from pdgs.provenance import record
        from pdgs.trainer.export import export_bundle

        made_by = record("pdgs-export", argv)
        print(export_bundle(args.checkpoint, args.out, args.name, check_upper_face_gain(args.upper_face_gain),
                            made_by))

    return exit_code_of("pdgs-export", go)


if __name__ == "__main__":
    raise SystemExit(main())
