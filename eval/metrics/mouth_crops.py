"""Mouth crops where articulation shows, for looking at what the closure statistics count
(`pdgs-eval` writes them beside the closure ladder: mouths.png, mouths_speech.png; docs/metrics.md):
per /p b m/ segment the frame whose lip gap is that segment's minimum (the frame `segment_minima`
counts), and per silence of pdgs.pauses.REST_MIN_SECONDS or more its centre frame (the middle of what `rest_gap`
measures). Each tile is the box around that frame's own lips, captioned with the phone and the gap.

Shapes: gap [T] float (NaN: no face), intervals [(start s, end s, label)], frames [T, H, W, 3] uint8
(or a sequence of [H, W, 3]), meshes [T, 478, 2] float pixels (NaN rows: no face). Tiles [TILE_H,
TILE_W, 3] uint8; sheets [HEADER_H + rows x TILE_H, LABEL_W + columns x TILE_W, 3] uint8. Torch-free.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pdgs.eval.metrics.closure import OPEN_VOWELS, centre_frames, rest_frames, segment_minimum_frames
from pdgs.timebase import FPS

TILE_W, TILE_H = 120, 72  # px, one crop (5:3, about a mouth and its surroundings)
LABEL_W, HEADER_H = 150, 22  # px, the row names' column and the title line
MAX_TILES = 24  # per row: the first ones in time (a 30 s ladder clip holds about 20 /p b m/)
CROP_MARGIN = 0.35  # of the mouth width on each side (as pdgs.mouth_box), before the box takes the tile's shape
LIP_IDS = (0, 13, 14, 17, 37, 39, 40, 61, 84, 91, 146, 181, 185, 267, 269, 270, 291, 314, 321, 375, 405, 409)


class Pick(NamedTuple):
    """One tile's frame: phone label, frame index (None: no frame with a face), its gap (NaN: none)."""

    label: str
    frame: int | None
    gap: float


def closure_picks(gap, intervals, fps: float = FPS) -> list[Pick]:
    """Per P/B/M interval, in time order: the frame of its minimum (closure.segment_minimum_frames,
    the frame closure.segment_minima counts)."""
    g = np.asarray(gap, np.float64).reshape(-1)
    return [Pick(label, k, float("nan") if k is None else float(g[k]))
            for label, k in segment_minimum_frames(g, intervals, fps)]


def pause_picks(gap, intervals, fps: float = FPS) -> list[Pick]:
    """Per SIL / SP interval of at least REST_MIN_SECONDS (the rest gap's silences), in time order:
    the centre frame of its measured part (closure.rest_frames), labelled "pause"."""
    g = np.asarray(gap, np.float64).reshape(-1)
    return [Pick("pause", int(idx[len(idx) // 2]), float(g[idx[len(idx) // 2]]))
            for idx in rest_frames(intervals, fps, len(g)) if len(idx)]


def open_vowel_picks(gap, intervals, fps: float = FPS) -> list[Pick]:
    """Two of the open vowels' centre frames (the frames `open_vowel_gap` takes its median over):
    the one whose gap is that median (the lower middle one of an even count) and the widest, in that
    order (one pick when they are the same frame; none without an open vowel with a face)."""
    g = np.asarray(gap, np.float64).reshape(-1)
    found = [(lab, t) for lab, t in centre_frames(intervals, OPEN_VOWELS, fps, len(g)) if np.isfinite(g[t])]
    if not found:
        return []
    order = sorted(range(len(found)), key=lambda i: (g[found[i][1]], found[i][1]))
    picks = [found[order[(len(order) - 1) // 2]], found[order[-1]]]
    if picks[0] == picks[1]:
        picks = picks[:1]
    return [Pick(lab, t, float(g[t])) for lab, t in picks]


def mouth_tile(frame: np.ndarray, mesh: np.ndarray | None, caption: str) -> np.ndarray:
    """The crop around the lips of mesh [478, 2] (the frame's own pixels) in frame [H, W, 3] uint8,
    widened to the tile's 5:3 about its centre and resized to [TILE_H, TILE_W, 3], the caption on
    it; a grey tile saying "no face" where mesh is None or not finite."""
    import cv2

    tile = np.full((TILE_H, TILE_W, 3), 200, np.uint8)
    lips = None if mesh is None else np.asarray(mesh, np.float64)[list(LIP_IDS)]
    if lips is None or not np.all(np.isfinite(lips)):
        _text(tile, f"{caption} no face", (4, TILE_H // 2))
        return tile
    lo, hi = lips.min(0), lips.max(0)  # as pdgs.mouth_box, not clipped to the frame: the mouth stays centred
    pad = CROP_MARGIN * float(hi[0] - lo[0])
    (cx, cy), (bw, bh) = (lo + hi) / 2, hi - lo + 2 * pad
    half_w = max(bw, bh * TILE_W / TILE_H, 4) / 2
    half_h = half_w * TILE_H / TILE_W
    # the box may reach past the frame: the frame is padded with grey there
    pad = int(np.ceil(max(half_w, half_h))) + 1
    padded = cv2.copyMakeBorder(np.ascontiguousarray(frame), pad, pad, pad, pad, cv2.BORDER_CONSTANT,
                                value=(200, 200, 200))
    xa, xb = int(round(cx - half_w)) + pad, int(round(cx + half_w)) + pad
    ya, yb = int(round(cy - half_h)) + pad, int(round(cy + half_h)) + pad
    crop = padded[ya:max(yb, ya + 1), xa:max(xb, xa + 1)]
    tile = cv2.resize(crop, (TILE_W, TILE_H), interpolation=cv2.INTER_CUBIC if crop.shape[1] < TILE_W
                      else cv2.INTER_AREA)
    _text(tile, caption, (3, 12))
    return tile


def row_tiles(frames, meshes, picks: list[Pick]) -> list[np.ndarray]:
    """The tiles of `picks` (at most MAX_TILES) cut from frames with their meshes; a pick without a
    frame gives the "no face" tile."""
    out = []
    for p in picks[:MAX_TILES]:
        caption = f"{p.label} {p.gap:.3f}" if np.isfinite(p.gap) else p.label
        if p.frame is None:
            out.append(mouth_tile(np.zeros((TILE_H, TILE_W, 3), np.uint8), None, caption))
        else:
            out.append(mouth_tile(np.asarray(frames[p.frame]), meshes[p.frame], caption))
    return out


def compose_sheet(rows: list[tuple[str, list[np.ndarray]]], title: str) -> np.ndarray:
    """One sheet: the title line, then one row per (name, tiles), the name in the left column; rows
    of different lengths are left-aligned on a white background, at least as wide as the title."""
    import cv2

    n_c = max([len(t) for _, t in rows] + [1])
    (title_w, _), _ = cv2.getTextSize(title, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    width = max(LABEL_W + n_c * TILE_W, title_w + 12)  # the title is never cut
    img = np.full((HEADER_H + max(1, len(rows)) * TILE_H, width, 3), 255, np.uint8)
    _text(img, title, (6, 15), (20, 20, 20), 0.45)
    for r, (name, tiles) in enumerate(rows):
        y = HEADER_H + r * TILE_H
        for i, part in enumerate(_wrap(name, 20)[:3]):
            _text(img, part, (6, y + 22 + 16 * i), (20, 20, 20), 0.4)
        for c, tile in enumerate(tiles):
            img[y:y + TILE_H, LABEL_W + c * TILE_W:LABEL_W + (c + 1) * TILE_W] = tile
    return img


def _text(img, text: str, org, colour=(255, 255, 0), scale: float = 0.35) -> None:
    """Text with a dark outline (readable on skin and on white)."""
    import cv2

    if colour == (255, 255, 0):
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _wrap(text: str, width: int) -> list[str]:
    words, lines = text.split(), [""]
    for w in words:
        if lines[-1] and len(lines[-1]) + 1 + len(w) > width:
            lines.append(w)
        else:
            lines[-1] = f"{lines[-1]} {w}".strip()
    return lines
