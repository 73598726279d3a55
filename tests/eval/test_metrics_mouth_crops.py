"""Mouth crops (pdgs.eval.metrics.mouth_crops) on synthetic tracks and frames with known answers:
the frames picked are the ones the closure statistics count, and each tile shows that frame's mouth."""

from __future__ import annotations

import numpy as np

from pdgs.eval.metrics import mouth_crops as mc
from pdgs.eval.metrics.closure import closure_stats, segment_minima

FPS = 25.0


def test_each_segment_shows_the_frame_its_minimum_comes_from():
    """A one-frame closure next to a /b/ (the widened window) is the pick, as segment_minima counts
    it; a segment whose frames have no face gives a pick without a frame."""
    gap = np.full(20, 0.15)
    gap[5] = 0.01  # the frame after the /b/ interval [0.12, 0.2) = frames 3-4
    gap[12:15] = np.nan  # the /m/ of [0.52, 0.56) and its neighbours: no face
    ivs = [(0.0, 0.12, "SIL"), (0.12, 0.2, "B"), (0.2, 0.52, "AA1"), (0.52, 0.56, "M"), (0.56, 0.8, "SIL")]
    picks = mc.closure_picks(gap, ivs, FPS)
    assert [p.label for p in picks] == ["B", "M"]
    assert picks[0].frame == 5 and picks[0].gap == segment_minima(gap, ivs, FPS)[0] == 0.01
    assert picks[1].frame is None and np.isnan(picks[1].gap)


def test_pauses_show_the_centre_of_each_long_silence():
    gap = np.linspace(0.0, 0.2, 100)  # 4 s
    ivs = [(0.0, 0.5, "SIL"), (0.5, 1.0, "AA"), (1.0, 2.2, "SP"), (2.2, 2.4, "B"), (2.4, 3.6, "SIL")]
    picks = mc.pause_picks(gap, ivs, FPS)
    # 1.0-2.2 s less 0.2 s each end: centres of frames 30-49, the middle one; 0.5 s of SIL is too short
    assert [(p.label, p.frame) for p in picks] == [("pause", 40), ("pause", 75)]
    assert picks[0].gap == gap[40]


def test_open_vowels_show_the_median_and_the_widest_centre_frame():
    """The picks are centre frames of open vowels only (the frames open_vowel_gap counts): the one at
    that median, then the widest; a vowel whose centre has no face is passed over."""
    gap = np.full(50, 0.02)
    ivs = [(0.0, 0.2, "AA1"), (0.2, 0.4, "IY"), (0.4, 0.6, "AE"), (0.6, 0.8, "EH"), (0.8, 1.0, "AO"),
           (1.0, 1.2, "OW"), (1.2, 2.0, "SIL")]
    for (a, b, _), g in zip(ivs, (0.10, 0.30, 0.20, 0.05, np.nan, 0.15), strict=False):
        gap[int((a + b) / 2 * FPS)] = g  # centres: frames 2, 7, 12, 17, 22, 27
    picks = mc.open_vowel_picks(gap, ivs, FPS)
    # open vowels with a face: AA 0.10, AE 0.20, EH 0.05, OW 0.15 (IY is not open, AO has no face)
    assert closure_stats(gap, ivs, FPS)["open_vowel_gap"] == np.median([0.10, 0.20, 0.05, 0.15])
    assert [(p.label, p.frame, p.gap) for p in picks] == [("AA", 2, 0.10), ("AE", 12, 0.20)]
    one = mc.open_vowel_picks(gap, ivs[:1], FPS)
    assert [(p.label, p.frame) for p in one] == [("AA", 2)]
    assert mc.open_vowel_picks(gap, [(0.0, 2.0, "SIL")], FPS) == []


def test_a_row_keeps_its_pauses_and_vowels_when_closures_fill_it():
    """crops_on: with more /p b m/ segments than a row holds, the first closures give way to the
    pause and the two vowels, which are always shown."""
    from pdgs.eval.ladder import crops_on

    n = 200
    gap = np.full(n, 0.1)
    ivs, t = [], 0.0
    for _ in range(mc.MAX_TILES):
        ivs += [(t, t + 0.08, "M"), (t + 0.08, t + 0.2, "AA")]
        t += 0.2
    ivs += [(t, t + 2.0, "SIL")]
    gap[[int((a + b) / 2 * FPS) for a, b, lab in ivs if lab == "AA"][3]] = 0.3  # the widest vowel
    frame, mesh = _mouth_frame(64, 64)
    tiles = crops_on([frame] * n, np.stack([mesh] * n), gap, ivs, 0)
    assert len(tiles) == mc.MAX_TILES
    row = mc.closure_picks(gap, ivs, FPS)[:mc.MAX_TILES - 3] + mc.pause_picks(gap, ivs, FPS)
    row += mc.open_vowel_picks(gap, ivs, FPS)
    assert [p.label for p in row[-3:]] == ["pause", "AA", "AA"] and row[-1].gap == 0.3
    assert all(np.array_equal(a, b) for a, b in zip(tiles, mc.row_tiles([frame] * n, np.stack([mesh] * n), row),
                                                     strict=True))


def _mouth_frame(cx: int, cy: int, size: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """A grey frame with a red mouth 30 x 12 px at (cx, cy), and a mesh whose lip points outline it."""
    frame = np.full((size, size, 3), 90, np.uint8)
    frame[max(0, cy - 6):cy + 6, max(0, cx - 15):cx + 15] = (220, 30, 30)
    mesh = np.full((478, 2), np.nan)
    rng = np.random.default_rng(0)
    mesh[list(mc.LIP_IDS)] = np.stack([rng.uniform(cx - 15, cx + 15, len(mc.LIP_IDS)),
                                       rng.uniform(cy - 6, cy + 6, len(mc.LIP_IDS))], 1)
    mesh[61], mesh[291] = (cx - 15, cy), (cx + 15, cy)
    return frame, mesh


def test_a_tile_is_centred_on_the_frames_own_mouth_even_at_the_edge():
    for cx, cy in ((64, 64), (14, 120)):  # the second mouth reaches past the frame's corner
        frame, mesh = _mouth_frame(cx, cy)
        tile = mc.mouth_tile(frame, mesh, "")
        assert tile.shape == (mc.TILE_H, mc.TILE_W, 3) and tile.dtype == np.uint8
        red = (tile[..., 0] > 150) & (tile[..., 1] < 100)
        ys, xs = np.nonzero(red)
        assert abs(xs.mean() - mc.TILE_W / 2) < 4 and abs(ys.mean() - mc.TILE_H / 2) < 4
        # the mouth takes its width less the margins: 1 / (1 + 2 x CROP_MARGIN) of the tile
        assert abs((xs.max() - xs.min() + 1) / mc.TILE_W - 1 / (1 + 2 * mc.CROP_MARGIN)) < 0.06


def test_no_face_gives_a_grey_tile_and_rows_keep_their_order():
    frame, mesh = _mouth_frame(64, 64)
    frames, meshes = np.stack([frame, np.zeros_like(frame)]), np.stack([mesh, np.full_like(mesh, np.nan)])
    picks = [mc.Pick("B", 0, 0.01), mc.Pick("M", 1, 0.02), mc.Pick("P", None, float("nan"))]
    tiles = mc.row_tiles(frames, meshes, picks)
    assert len(tiles) == 3
    assert (tiles[0][..., 0] > 150).any()  # the red mouth
    for grey in tiles[1:]:  # no face on frame 1; no frame at all for the /p/
        assert np.median(grey) == 200
    many = mc.row_tiles(frames, meshes, [mc.Pick("B", 0, 0.01)] * (mc.MAX_TILES + 5))
    assert len(many) == mc.MAX_TILES


def test_a_sheet_has_a_row_per_stage_and_is_never_narrower_than_its_title():
    tile = np.zeros((mc.TILE_H, mc.TILE_W, 3), np.uint8)
    sheet = mc.compose_sheet([("real frames", [tile] * 3), ("model", [tile])], "t")
    assert sheet.shape == (mc.HEADER_H + 2 * mc.TILE_H, mc.LABEL_W + 3 * mc.TILE_W, 3)
    y1 = mc.HEADER_H + mc.TILE_H
    assert (sheet[mc.HEADER_H:y1, mc.LABEL_W:] == 0).all()  # three black tiles in the first row
    assert (sheet[y1:, mc.LABEL_W + mc.TILE_W:] == 255).all()  # one in the second, white after it
    wide = mc.compose_sheet([("speech", [tile])], "a long title " * 20)
    assert wide.shape[1] > mc.LABEL_W + mc.TILE_W
