"""Region masks and their PSNR on synthetic frames with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdgs.eval.metrics import regions


def _person_and_face(size=64):
    person = np.zeros((size, size), np.uint8)
    person[20:, 16:48] = 255  # a block from row 20 down
    face = np.zeros((size, size), np.uint8)
    face[20:40, 20:44] = 255
    return person, face


def test_masks_cover_what_they_say():
    person, face = _person_and_face()
    lips = np.array([[26.0, 34.0], [38.0, 34.0], [32.0, 32.0], [32.0, 37.0]])
    m = regions.region_masks(person, face, lips)
    assert m["mouth"][29:40, 23:41].all() and m["mouth"].sum() == 11 * 18  # width 12: 3 px on every side
    assert not (m["torso"] & (face > 0)).any() and m["torso"][60, 17] and not m["torso"][10, 30]
    assert m["edge"][20, 30] and m["edge"][25, 16] and not m["edge"][50, 32] and not m["edge"][0, 0]
    assert m["edge"].sum() > 0 and not m["edge"][40, 32]  # the inside, 8 px from every edge


def test_region_psnr_sees_only_its_pixels():
    person, face = _person_and_face()
    lips = np.array([[26.0, 34.0], [38.0, 34.0], [32.0, 32.0], [32.0, 37.0]])
    masks = [regions.region_masks(person, face, lips)]
    real = np.full((64, 64, 3), 100, np.uint8)
    ren = real.copy()
    ren[masks[0]["mouth"]] = 110  # an error in the mouth box only
    p = regions.region_psnr([ren], [real], masks)
    assert p["mouth"] == pytest.approx(10 * math.log10(255.0 ** 2 / 100.0))
    assert p["torso"] == math.inf and p["edge"] == math.inf
    empty = [{k: np.zeros((64, 64), bool) for k in regions.REGIONS}]
    assert regions.region_psnr([ren], [real], empty) == {k: None for k in regions.REGIONS}


def test_error_share_is_the_regions_part_of_the_squared_error():
    person, face = _person_and_face()
    lips = np.array([[26.0, 34.0], [38.0, 34.0], [32.0, 32.0], [32.0, 37.0]])
    masks = [regions.region_masks(person, face, lips)] * 2
    real = np.full((64, 64, 3), 100, np.uint8)
    ren = real.copy()
    ren[masks[0]["mouth"]] = 110  # 198 px off by 10 in the mouth box
    ren[2, 2] = 100 + 30  # one plate pixel off by 30: 9 x the squared error of a mouth pixel
    share = regions.error_share([ren, real], [real, real], masks)
    assert share["mouth"] == pytest.approx(198 / (198 + 9))
    assert share["torso"] == 0.0 and share["edge"] == 0.0
    assert regions.error_share([real], [real], masks[:1]) == dict.fromkeys(regions.REGIONS)


def test_the_eyes_box_and_its_closed_lid_psnr():
    """The eyes box: the points' box with a quarter of its height on every side, clipped; empty
    without points. Its closed-lid PSNR scores only the frames whose blink reaches 0.5."""
    person, face = _person_and_face()
    lips = np.array([[26.0, 34.0], [38.0, 34.0], [32.0, 32.0], [32.0, 37.0]])
    eyes = np.array([[22.0, 24.0], [42.0, 24.0], [30.0, 20.0], [30.0, 28.0]])  # x 22-42, y 20-28: pad 2
    m = regions.region_masks(person, face, lips, eyes)
    assert m["eyes"][18:31, 20:45].all() and m["eyes"].sum() == 13 * 25
    assert not regions.region_masks(person, face, lips)["eyes"].any()
    edge = regions.eyes_mask(np.array([[0.0, 0.0], [10.0, 8.0]]), 64)
    assert edge[0:11, 0:13].all() and edge.sum() == 11 * 13  # clipped at the frame's corner
    real = np.full((64, 64, 3), 100, np.uint8)
    open_lids, closed = real.copy(), real.copy()
    open_lids[m["eyes"]] = 140  # a large error on an open-lid frame, not scored
    closed[m["eyes"]] = 110
    assert regions.eyes_closed_psnr([open_lids, closed, real], [real] * 3, [m] * 3,
                                    np.array([0.2, 0.5, 0.9])) == math.inf  # a perfect frame among them
    assert regions.eyes_closed_psnr([open_lids, closed], [real] * 2, [m] * 2, np.array([0.2, 0.9])) == \
        pytest.approx(10 * math.log10(255.0 ** 2 / 100.0))
    assert regions.eyes_closed_psnr([closed], [real], [m], np.array([0.49])) is None
