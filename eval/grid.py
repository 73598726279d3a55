"""`pdgs-eval --grid BUNDLE... --speech F [--transcript T] --out grid.png`: the phoneme x identity grid
(the paper's Fig. 5). Every avatar speaks the same utterance (reference pose, eyes open); per column
the frame at the centre of one phoneme (the longest interval of that phone in the utterance: /p/,
/m/, /f/, /uw/, /aa/, /iy/, and the longest pause), rows the avatars, each cell the avatar's face crop.
With several --speech, each column takes the first utterance that has its phone. A phoneme no
utterance has gives a grey cell marked "absent"."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError, exit_code_of
from pdgs.timebase import FPS

COLUMNS = (("P", "/p/ closure"), ("M", "/m/"), ("F", "/f/"), ("UW", "/uw/"), ("AA", "/aa/"), ("IY", "/iy/"),
           ("SIL", "/sil/"))
SILENCES = ("SIL", "SP")
CELL = 160  # px, each cell's side
LABEL_W, HEADER_H = 120, 44  # px, the row-label column and the header row


def pick_frames(intervals, n_frames: int, phones=tuple(p for p, _ in COLUMNS)) -> dict[str, tuple[int, float] | None]:
    """Per phone: (frame, centre time s) of the longest interval with that label (SIL: the longest
    SIL or SP away from the utterance's ends, else the longest at an end), the frame that shows the
    interval's midpoint; None where the utterance has no such phone. Labels normalised (stress)."""
    from pdgs.phonemes import id_to_phone, phone_to_id

    ivs = [(float(a), float(b), id_to_phone(phone_to_id(str(lab)))) for a, b, lab in intervals]
    end = max((b for _, b, _ in ivs), default=0.0)
    out: dict[str, tuple[int, float] | None] = {}
    for phone in phones:
        if phone in SILENCES:
            cands = [iv for iv in ivs if iv[2] in SILENCES]
            inner = [iv for iv in cands if iv[0] > 1e-6 and iv[1] < end - 1e-6]
            cands = inner or cands
        else:
            cands = [iv for iv in ivs if iv[2] == phone]
        if not cands:
            out[phone] = None
            continue
        a, b, _ = max(cands, key=lambda iv: iv[1] - iv[0])
        mid = (a + b) / 2
        out[phone] = (min(n_frames - 1, max(0, math.floor(mid * FPS))), mid)
    return out


def avatar_cells(bundle_path: Path, utterances: list[tuple], picks: dict, cell: int = CELL) -> dict[str, np.ndarray]:
    """The avatar's face crops [cell, cell, 3] uint8 at the picked frames, rendered by the player at the
    reference pose. utterances: (features [T, 4, 81], tokens [T]) per speech; picks: phone ->
    (utterance index, frame, s) or None. The crop box comes from mediapipe on the undeformed avatar
    (the whole frame where it finds no face)."""
    import cv2

    from pdgs.eval.metrics.image import crop, face_crop_box
    from pdgs.eval.metrics.landmarks import MediapipeLips
    from pdgs.pixels import to_rgb8
    from pdgs.player.bundle import load_bundle
    from pdgs.player.motion import MotionModel, playback_tracks
    from pdgs.player.play import BundlePlayer

    bundle = load_bundle(bundle_path)
    player = BundlePlayer(bundle)
    model = MotionModel.of(bundle)
    pose = playback_tracks(bundle, 1, "still")[0][0]
    rest = to_rgb8(player.frame(None, pose))
    with MediapipeLips(video=False) as mp:
        mesh = mp.mesh(rest)
    h, w = rest.shape[:2]
    box = (0, 0, w, h) if mesh is None else face_crop_box(mesh[:468], (h, w), margin=0.08)
    deforms: dict[int, np.ndarray] = {}
    cells = {}
    for phone, pick in picks.items():
        if pick is None:
            continue
        u, frame = pick[0], pick[1]
        if u not in deforms:
            features, tokens = utterances[u]
            deforms[u] = model.run(features, tokens, np.zeros(len(features), np.float32))[0]
        img = crop(to_rgb8(player.frame(deforms[u][frame], pose)), box)
        cells[phone] = cv2.resize(np.ascontiguousarray(img), (cell, cell), interpolation=cv2.INTER_AREA)
    return cells


def pick_across(utterances_intervals: list[tuple[list, int]], phones=tuple(p for p, _ in COLUMNS)) -> dict:
    """Per phone: (utterance index, frame, centre s) from the first utterance (intervals, n_frames)
    that has it (`pick_frames`), or None."""
    per = [pick_frames(ivs, n, phones) for ivs, n in utterances_intervals]
    out = {}
    for phone in phones:
        out[phone] = next(((u, *p[phone]) for u, p in enumerate(per) if p[phone] is not None), None)
    return out


def _text(img, text: str, org, scale: float = 0.5, colour=(20, 20, 20)) -> None:
    import cv2

    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def compose(rows: list[tuple[str, dict[str, np.ndarray]]], captions: dict[str, str | None], cell: int = CELL,
            columns=COLUMNS) -> np.ndarray:
    """The grid image [HEADER_H + R cell, LABEL_W + C cell, 3] uint8: a header with each column's
    phoneme and caption (None: "absent"), a left column with each avatar's name, white background."""
    n_r, n_c = len(rows), len(columns)
    img = np.full((HEADER_H + n_r * cell, LABEL_W + n_c * cell, 3), 255, np.uint8)
    for c, (phone, label) in enumerate(columns):
        x = LABEL_W + c * cell
        _text(img, label, (x + 6, 18), 0.55)
        caption = captions.get(phone)
        _text(img, "absent" if caption is None else caption[:cell // 8], (x + 6, 36), 0.4, (90, 90, 90))
    for r, (name, cells) in enumerate(rows):
        y = HEADER_H + r * cell
        for i, part in enumerate(_wrap(name, 12)[:4]):
            _text(img, part, (6, y + cell // 2 - 8 + 18 * i), 0.5)
        for c, (phone, _) in enumerate(columns):
            x = LABEL_W + c * cell
            if phone in cells:
                img[y:y + cell, x:x + cell] = cells[phone]
            else:
                img[y + 1:y + cell - 1, x + 1:x + cell - 1] = 200
                _text(img, "absent", (x + cell // 2 - 28, y + cell // 2), 0.5, (90, 90, 90))
    return img


def _wrap(text: str, width: int) -> list[str]:
    return [text[i:i + width] for i in range(0, len(text), width)] or [""]


def make_grid(bundles: list[Path], speech: list[tuple[Path, Path | None]], out: Path, cell: int = CELL) -> dict:
    """Render the grid to `out` (PNG, atomic) from (speech, transcript) pairs.
    -> {"picks": {phone: (utterance, frame, s) | None}, "rows": avatar names}."""
    from pdgs.eval.ladder import speech_inputs
    from pdgs.png import write_png

    inputs = [speech_inputs(sp, tr) for sp, tr in speech]
    picks = pick_across([(ivs, len(f)) for f, ivs, _, _ in inputs])
    names = [Path(sp).stem for sp, _ in speech]
    captions = {ph: None if p is None else (f"{p[2]:.2f} s" if len(speech) == 1 else f"{names[p[0]]} {p[2]:.2f}s")
                for ph, p in picks.items()}
    rows = []
    for b in bundles:
        print(f"pdgs-eval: grid: {b}", file=sys.stderr)
        rows.append((Path(b).name, avatar_cells(Path(b), [(f, tok) for f, _, tok, _ in inputs], picks, cell)))
    write_png(out, compose(rows, captions, cell))
    return {"picks": picks, "rows": [n for n, _ in rows]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pdgs-eval --grid", description=__doc__.splitlines()[0])
    ap.add_argument("--grid", nargs="*", type=Path, required=True, metavar="BUNDLE", help="the avatars (rows)")
    ap.add_argument("--speech", type=Path, action="append", required=True,
                    help="the utterance every avatar speaks (repeatable: a column takes the first with its phone)")
    ap.add_argument("--transcript", type=Path, action="append",
                    help="the transcript of each --speech, in order (default: the .txt beside it)")
    ap.add_argument("--out", type=Path, required=True, help="the grid PNG")
    ap.add_argument("--cell", type=int, default=CELL, help=f"cell side in pixels ({CELL})")
    args = ap.parse_args(argv)
    return exit_code_of("pdgs-eval", _run, args)


def _run(args: argparse.Namespace) -> int:
    from pdgs.bundle_format import is_bundle
    from pdgs.eval.ladder import speech_pairs

    if not args.grid:
        raise PdgsError("--grid needs at least one bundle")
    for b in args.grid:
        if not is_bundle(b):
            raise PdgsError(f"{b}: not a bundle (no bundle.json; make one with pdgs-export)")
    if args.cell < 32:
        raise PdgsError("--cell must be at least 32 pixels")
    if args.out.suffix.lower() != ".png":
        raise PdgsError(f"{args.out}: --out must be a .png file")
    make_grid(args.grid, speech_pairs(args.speech, args.transcript), args.out, args.cell)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
