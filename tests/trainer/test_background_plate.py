"""The background plate (trainer/prepare/masks.py `background_plate`) on synthetic frames whose
background is known: a bright gradient behind a dark disc (the person) that sways, so that its middle
is covered in every sample and has to be inpainted."""

import cv2
import numpy as np

from pdgs.trainer.prepare.masks import background_plate

S = 128


def _scene(n: int = 24):
    yy, xx = np.mgrid[0:S, 0:S].astype(np.float64)
    background = np.stack([150 + 60 * xx / S, 170 + 40 * yy / S, np.full((S, S), 140.0)], -1)
    frames, masks = [], []
    for i in range(n):
        cx = S / 2 + 14 * np.sin(2 * np.pi * i / n)
        person = (xx - cx) ** 2 + (yy - S / 2) ** 2 <= 30.0 ** 2
        frame = np.where(person[..., None], 25.0, background)  # a dark person (hair, a suit)
        frames.append(frame.round().astype(np.uint8))
        masks.append(person.astype(np.uint8) * 255)
    return background, frames, masks


def test_plate_is_the_background_where_the_person_ever_left_it():
    background, frames, masks = _scene()
    plate, share = background_plate(frames, masks)
    covered = np.all(np.stack(masks) > 0, 0)
    assert 0.02 < share < 0.3
    # uncovered in some sample by more than the plate's margin around the person mask (4 px)
    near = cv2.dilate(covered.astype(np.uint8), np.ones((13, 13), np.uint8)) > 0
    err = np.abs(plate.astype(np.float64) - background)[~near].max(-1)
    assert err.max() <= 1.0


def test_inpainted_hole_has_no_dark_outline():
    """The hole's fill comes from the background around it: no pixel of it, its edge included, is much
    darker than the darkest background (the edge once took the hole's zeros in at a quarter of the
    size and drew a dotted dark outline that showed through the avatar's edges)."""
    background, frames, masks = _scene()
    plate, _ = background_plate(frames, masks)
    covered = np.all(np.stack(masks) > 0, 0)
    grey = plate.astype(np.float64).mean(-1)
    darkest = background.mean(-1).min()
    assert grey[covered].min() >= darkest - 10.0
    truth = background.mean(-1)[covered]
    assert np.abs(grey[covered] - truth).mean() < 8.0
