"""Give an exported bundle the tracks.npz of the current export from the dataset it was trained on,
without the run: the rest in pauses (`rest_face`, `rest_mask`, trainer/rest_face.py) and the blink
shape (`blink_shape`, trainer/blink_shape.py) and the motion model's gain per vertex (`motion_gain`,
trainer/rest_face.py); a bundle exported before them rests at the closed-lip
neutral in every pause and blinks only as far as its motion model learned to.

    .venv/bin/python -P scripts/refresh_tracks.py BUNDLE DATASET [--upper-face-gain G]

tracks.npz is written by the export's own `write_tracks`, the manifest's checksums are rebuilt, and
the bundle is replaced whole (`pdgs.atomic.atomic_dir`: a copy renamed into place). The dataset must
be the bundle's: its frame count (the manifest's training.dataset_frames) and blink track must match,
and its head poses lie within POSE_TOLERANCE of the bundle's (which the run may have refined)."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from pdgs.atomic import atomic_dir
from pdgs.bundle_format import file_entries, read_manifest, write_manifest
from pdgs.errors import PdgsError, exit_code_of
from pdgs.trainer.export import write_tracks
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.rest_face import UPPER_FACE_GAIN, check_upper_face_gain

POSE_TOLERANCE = 0.1  # the most a run's refined head pose matrix entry lies from the dataset's


def refresh(bundle: Path, dataset: Path, upper_face_gain: float = UPPER_FACE_GAIN) -> dict:
    """Rewrite bundle/tracks.npz from the dataset -> write_tracks' summary ({"pause_frames": n (0: the
    closed neutral), "lid_closing_mm": of a full blink})."""
    manifest = read_manifest(bundle)
    ds = load_dataset(dataset)
    frames = manifest.get("training", {}).get("dataset_frames")
    with np.load(bundle / "tracks.npz", allow_pickle=False) as z:
        poses = z["head_pose"]  # kept: a run's passes may have refined them (trainer/head_track.py)
        torso = z["torso_motion"] if "torso_motion" in z else None
        blink = z["blink"]
    # The blink track is the dataset's, as tracked; the poses only near it: a run's refinement moves
    # them (by up to 0.034 on the shipped bundles' matrices)
    if frames not in (None, ds.n_frames) or len(poses) != ds.n_frames or len(blink) != ds.n_frames \
            or not np.allclose(blink, np.asarray(ds.blink, np.float32), atol=1e-6) \
            or not np.allclose(poses, np.asarray(ds.head_pose, np.float32), atol=POSE_TOLERANCE):
        raise PdgsError(f"{dataset} is not the dataset {bundle} was trained on "
                        "(its frames, blink track or head poses differ)")
    with atomic_dir(bundle) as part:
        shutil.copytree(bundle, part, dirs_exist_ok=True)
        info = write_tracks(part / "tracks.npz", ds, torso, poses, upper_face_gain)
        manifest["files"] = file_entries(part)
        write_manifest(part, manifest)  # last: a folder with a manifest is a finished bundle
    return info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="refresh_tracks", description=__doc__.splitlines()[0])
    ap.add_argument("bundle", type=Path, help="an exported bundle folder")
    ap.add_argument("dataset", type=Path, help="the pdgs-prepare dataset it was trained on")
    ap.add_argument("--upper-face-gain", type=float, default=UPPER_FACE_GAIN, metavar="G",
                    help=f"the share of the motion model's eye and brow motion played ({UPPER_FACE_GAIN})")
    args = ap.parse_args(argv)

    def go() -> int:
        info = refresh(args.bundle, args.dataset, check_upper_face_gain(args.upper_face_gain))
        print(json.dumps({"bundle": str(args.bundle), **info}))
        return 0

    return exit_code_of("refresh_tracks", go)


if __name__ == "__main__":
    sys.exit(main())
