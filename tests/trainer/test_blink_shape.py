"""trainer/blink_shape.py: the blink blendshape is the tracked eye motion per unit of blink (known
answers on synthetic tracks), confined to the eyes; the export ships it and the player adds it."""

from __future__ import annotations

import numpy as np

from pdgs.trainer.blink_shape import MIN_BLINK_STD, blink_shape_of, eye_mask
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.prepare.topology import EYELIDS, INNER_LIP_RING


def test_the_slope_of_the_eye_motion_on_the_blink_signal(obama):
    ds = load_dataset(obama)
    neutral = np.asarray(ds.neutral, np.float64)
    v, t = len(neutral), 400
    rng = np.random.default_rng(0)
    true = np.zeros((v, 3))
    up, lo = EYELIDS[0][:2]
    true[up, 1], true[lo, 1] = 0.002, -0.0005  # the upper lid comes 2 mm down, the lower 0.5 mm up
    blink = np.clip(rng.normal(0.2, 0.3, t), 0, 1)
    jaw = rng.normal(0, 0.004, (t, 1))  # talking: uncorrelated with the blinks
    res = blink[:, None, None] * true[None] + rng.normal(0, 2e-4, (t, v, 3))
    res[:, INNER_LIP_RING, 1] += jaw
    frames = np.arange(0, 350)
    shape, info = blink_shape_of(res, blink, frames, neutral)
    assert shape.dtype == np.float32 and shape.shape == (v, 3) and info["frames"] == 350
    np.testing.assert_allclose(shape[[up, lo]], true[[up, lo]], atol=1e-4)
    assert np.all(shape[INNER_LIP_RING] == 0)  # the mouth is outside the eye mask
    # both eyes averaged: one closes by up to 2.5 mm (the y part of its lid gap), the other not at all
    assert 0.5 < info["lid_closing_mm"] <= 1.25 + 0.05
    flat = np.full(t, 0.3) + rng.normal(0, MIN_BLINK_STD / 10, t)  # a clip without blinks
    shape, info = blink_shape_of(res, flat, frames, neutral)
    assert np.all(shape == 0) and info["frames"] == 0


def test_eye_mask_covers_both_eyes_and_spares_the_mouth(obama):
    mask = eye_mask(load_dataset(obama).neutral)
    assert mask.dtype == np.float32
    assert np.all(mask[[i for lid in EYELIDS for i in lid]] == 1)
    assert np.all(mask[INNER_LIP_RING] == 0)
    assert 0 < ((mask > 0) & (mask < 1)).sum()  # a falloff, not a seam


def test_the_export_ships_it_and_the_player_adds_it(tiny_bundle, obama):
    import dataclasses

    from pdgs.player.bundle import load_bundle
    from pdgs.player.motion import MotionModel

    ds = load_dataset(obama)
    b = load_bundle(tiny_bundle[1])
    want, info = blink_shape_of(ds.residuals, ds.blink, ds.train_ids, ds.neutral)
    np.testing.assert_array_equal(b.blink_shape, want)
    t = 30
    feats = np.asarray(ds.features)[:t]
    tokens = np.asarray(ds.phone_tokens)[:t].astype(np.int64)
    blink = np.linspace(0, 1, t).astype(np.float32)
    shape = np.random.default_rng(1).normal(0, 1e-3, (b.num_vertices, 3)).astype(np.float32)
    with np.load(tiny_bundle[1] / "tracks.npz") as z:
        assert z["blink_mean"] == np.float32(info["blink_mean"]) and b.blink_mean == z["blink_mean"]
    plain, _ = MotionModel.of(dataclasses.replace(b, blink_shape=np.zeros_like(shape))).run(feats, tokens, blink)
    added, _ = MotionModel.of(dataclasses.replace(b, blink_shape=shape, blink_mean=0.25)).run(feats, tokens, blink)
    np.testing.assert_allclose(added - plain, (blink - 0.25)[:, None, None] * shape[None], atol=1e-7)
