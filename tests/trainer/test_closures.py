"""Closures kept through every stage (issue 9): tracking smoothing that keeps a one-frame lip
closure, the neutral taken from the speaker's rest frames, mouth-interior Gaussians that fold
behind closed lips, and the closure-weighted motion losses."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pdgs.trainer.config import SeedConfig
from pdgs.trainer.losses import INNER_LIP_PAIRS, closure_frame_weights, lip_gap_loss, weighted_mean
from pdgs.trainer.prepare import facemodel, rest, topology
from pdgs.trainer.prepare.dataset import load_dataset
from pdgs.trainer.prepare.track import gaussian_smooth, smooth_landmarks
from pdgs.trainer.seed import INNER_LIP, _open_frame, mouth_triangles, seed_avatar


def _face(n_frames: int, gap_px: np.ndarray, seed: int = 0) -> np.ndarray:
    """A synthetic 478-point track [T, 478, 3] (pixels): a fixed random face whose inner lips 13 / 14
    are `gap_px` [T] apart, mouth corners 61 / 291 40 px apart, the head jittering by about 1 px."""
    rng = np.random.default_rng(seed)
    base = np.concatenate([rng.uniform(40, 120, (478, 2)), rng.uniform(-10, 10, (478, 1))], 1)
    base[61, :2], base[291, :2] = (60, 100), (100, 100)
    base[13, :2] = (80, 98)
    lm = np.repeat(base[None], n_frames, 0)
    lm[:, 14, :2] = np.stack([np.full(n_frames, 80.0), 98 + gap_px], 1)
    return lm + rng.normal(0, 1.0, (n_frames, 1, 3))  # rigid jitter: one shift per frame


def test_smoothing_keeps_a_one_frame_closure_and_smooths_the_head():
    gap = np.full(40, 8.0)
    gap[20] = 0.0  # a closure one frame long
    lm = _face(40, gap)
    old = gaussian_smooth(lm, 0.7)
    new = smooth_landmarks(lm, 0.7, topology.RIGID_IDS, topology.sharp_ids())
    g_old, g_new = rest.lip_gap(old), rest.lip_gap(new)
    assert g_new[20] < 1e-6 < 0.06 < g_old[20]  # the plain Gaussian fills it in, the new filter keeps it
    np.testing.assert_allclose(g_new, rest.lip_gap(lm), atol=1e-4)
    # the rigid jitter is reduced (a rigid point's frame-to-frame motion)
    rid = topology.RIGID_IDS[0]
    assert np.abs(np.diff(new[:, rid], axis=0)).mean() < 0.6 * np.abs(np.diff(lm[:, rid], axis=0)).mean()


def test_smoothing_of_a_still_face_is_the_identity_and_zero_sigma_copies():
    lm = np.repeat(_face(1, np.array([5.0]))[:1], 10, 0)
    np.testing.assert_allclose(smooth_landmarks(lm, 1.0, topology.RIGID_IDS, topology.sharp_ids()), lm, atol=1e-6)
    out = smooth_landmarks(lm, 0.0, topology.RIGID_IDS, topology.sharp_ids())
    assert out is not lm and np.array_equal(out, lm)


def test_smoothing_and_face_model_do_not_depend_on_their_blocks(monkeypatch):
    # both work a block of points (or frames) at a time so that memory stays flat in the video's
    # length: one point per block, a block that covers everything, and the default must agree
    gap = np.abs(np.sin(np.arange(30) / 3.0)) * 8
    lm = _face(30, gap).astype(np.float32)
    ref = smooth_landmarks(lm, 0.7, topology.RIGID_IDS, topology.sharp_ids(), block=478)
    np.testing.assert_array_equal(smooth_landmarks(lm, 0.7, topology.RIGID_IDS, topology.sharp_ids(), block=1), ref)
    f, c = facemodel.focal_for_fov(256, 20.0), 127.5
    whole = facemodel.build_face_model(ref, f, c, 1.5, 4, rest_ids=np.arange(5))
    monkeypatch.setattr(facemodel, "VERTEX_BLOCK", 5)
    monkeypatch.setattr(facemodel, "FRAME_BLOCK", 4)
    small = facemodel.build_face_model(ref, f, c, 1.5, 4, rest_ids=np.arange(5))
    for key in ("neutral", "residuals", "head_pose"):
        np.testing.assert_array_equal(small[key], whole[key])
    np.testing.assert_allclose(np.abs(small["weights"]), np.abs(whole["weights"]), atol=1e-6)  # signs of PCA axes
    err = facemodel.reprojection_errors(ref, whole["head_pose"], f, c,
                                        lambda fr: whole["neutral"] + whole["residuals"][fr], block=7)
    assert err.shape == (30, 478) and err.max() < 1e-3  # the residuals give back the track exactly
    np.testing.assert_array_equal(facemodel.eye_openness(whole["neutral"], whole["residuals"]),
                                  facemodel.eye_openness(whole["neutral"][None] + whole["residuals"]))


def test_rest_frames_are_closed_pause_frames_else_the_smallest_gaps():
    t = 100
    gap = np.full(t, 0.15)
    gap[10:20] = 0.01  # closed lips in a pause
    gap[50] = 0.0  # a closure in speech
    levels = np.full(t, -20.0)
    levels[5:25] = -70.0  # a 0.8 s pause
    levels[60:63] = -70.0  # 0.12 s: a stop, not a pause
    pauses = rest.pause_frames(levels, 25.0)
    assert pauses[5:25].all() and not pauses[60:63].any()
    ids, source = rest.rest_frames(gap, pauses)
    assert source == "closed_pauses" and list(ids) == list(range(10, 20))
    ids, source = rest.rest_frames(gap, np.zeros(t, bool))  # no pauses at all
    assert source == "smallest_gap" and 50 in ids and len(ids) == rest.MIN_REST_FRAMES
    assert set(ids) <= {50, *range(10, 20)}


def test_frame_levels_follow_the_samples():
    audio = np.concatenate([np.zeros(640), 0.1 * np.ones(640)]).astype(np.float32)
    lv = rest.frame_levels(audio, 2)
    assert lv[0] < -90 and abs(lv[1] - 20 * np.log10(0.1)) < 1e-6


def test_neutral_is_the_rest_face_not_the_median_of_speech():
    # a speaking face, open (gap 8 px) most of the time, closed in frames 0-9: the rest frames
    t = 60
    gap = np.full(t, 8.0)
    gap[:10] = 0.0
    lm = _face(t, gap)
    f, c = facemodel.focal_for_fov(256, 20.0), 127.5
    median = facemodel.build_face_model(lm, f, c, 1.5, 4)
    rested = facemodel.build_face_model(lm, f, c, 1.5, 4, rest_ids=np.arange(10))

    def neutral_gap(model):
        proj = facemodel.project(model["neutral"][None].astype(np.float64), model["head_pose"][:1], f, c)
        return rest.lip_gap(proj)[0]

    assert neutral_gap(median) > 0.15 and neutral_gap(rested) < 0.01
    # the residuals are the tracked mesh minus the new neutral: no lip opening on the rest frames
    res = rested["residuals"]
    opening = np.linalg.norm(res[:, 13] - res[:, 14], axis=1)  # metres
    assert opening[:10].max() < 1e-4 and opening[20:].min() > 1e-3


def test_closure_weights_widen_bilabials_and_weigh_pauses():
    tok = np.array([0, 5, 5, 26, 5, 5, 5, 40, 5])  # SIL, vowel, vowel, P, vowels, SP, vowel
    w = closure_frame_weights(tok, [26], [0, 40], 4.0, 1.0, widen=1)
    np.testing.assert_allclose(w, [2, 1, 5, 5, 5, 1, 1, 2, 1])
    assert np.all(closure_frame_weights(tok, [26], [0, 40], 0.0, 0.0) == 1)


def test_lip_gap_loss_compares_the_offsets_and_has_a_gradient_at_a_closure():
    v = 478
    tracked = torch.zeros(2, v, 3)
    tracked[:, 14, 1] = 0.01  # tracked: 1 cm open at the centre pair
    pred = torch.zeros(2, v, 3, requires_grad=True)  # predicted: fully closed
    loss = lip_gap_loss(pred, tracked)
    assert abs(loss.item() - 1.0 / len(INNER_LIP_PAIRS)) < 1e-5  # 1 cm on one pair of nine
    loss.backward()
    assert pred.grad[:, 14].abs().sum() > 0
    assert lip_gap_loss(tracked, tracked).item() == 0.0
    w = torch.tensor([1.0, 0.0])
    assert weighted_mean(torch.tensor([2.0, 10.0]), w).item() == 2.0


def test_mouth_triangles_span_the_opening_between_upper_and_lower_lip():
    tris = mouth_triangles()
    assert tris.shape == (18, 3) and set(tris.ravel()) == set(INNER_LIP)
    upper = set(INNER_LIP[1:10])
    lower = set(INNER_LIP[11:])
    for tri in tris:  # every triangle joins the two lips (it collapses when they meet)
        assert set(tri) & (upper | {78, 308}) and set(tri) & (lower | {78, 308})


def test_prepared_neutral_is_closed_and_mouth_gaussians_fold_behind_the_lips(obama):
    ds = load_dataset(obama)
    rest_info = ds.manifest["info"]["face"]["rest"]
    assert rest_info["neutral_gap"] < rest.CLOSED_BELOW and rest_info["frames"] >= rest.MIN_REST_FRAMES
    cfg = SeedConfig(face_per_triangle=2, mouth_points=200, rigid_points=100, static_points=100)
    avatar, info = seed_avatar(ds, cfg, np.random.default_rng(0))
    n_tri = len(ds.triangles)
    assert info["lips"] > 20 * cfg.lip_edge_points and info["face"] == n_tri * 2 + info["lips"]
    mouth = slice(info["face"], info["face"] + info["mouth"])
    means = avatar.means[mouth].detach().numpy().astype(np.float64)
    neutral = np.asarray(ds.neutral, np.float64)
    ring = neutral[list(INNER_LIP)]
    # at zero deformation (the rest face) the interior lies behind the lips and within the lip line
    nearest = np.argmin(np.linalg.norm(means[:, None, :2] - ring[None, :, :2], axis=-1), axis=1)
    assert np.all(means[:, 2] > ring[nearest, 2] + 0.002)  # z points into the face: behind the lips
    assert means[:, 1].min() > ring[:, 1].min() - 0.002 and means[:, 1].max() < ring[:, 1].max() + 0.002
    rest_spread = np.ptp(means[:, 1])
    # in an open frame it spreads over the opening
    d = torch.as_tensor(np.array(ds.residuals[_open_frame(ds)]), dtype=torch.float32)
    off = (d[avatar.bind_vertices[mouth]] * avatar.bind_weights[mouth][..., None]).sum(1).numpy()
    open_spread = np.ptp(means[:, 1] + off[:, 1])
    assert open_spread > 2 * rest_spread



def test_a_share_sets_the_weight_that_gives_its_frames_that_share_of_the_draws():
    """frame_draw_probabilities with blink_share / lip_share: the closed-lid (closed-lip) frames take
    exactly that share of the draws, the two groups overlapping or not, over the training frames
    only; a group that holds more than its share already keeps weight 0 (never drawn less than the
    rest); both shares 0 is the uniform draw (None); a share outside [0, 1) is an error."""
    from pdgs.trainer.losses import draw_shares, frame_draw_probabilities, share_weights

    blink = np.array([0.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.6], np.float32)
    gap = np.array([0.01, 0.02, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3], np.float32)
    frames = np.arange(9)  # frame 9 is a test frame
    lids, lips = blink[frames] >= 0.5, gap[frames] < 0.06  # 1 of 9 and 2 of 9, frame 0 in both
    p = frame_draw_probabilities(blink, frames, 0.25)
    assert p[lids].sum() == pytest.approx(0.25) and len(p) == 9
    np.testing.assert_allclose(p[~lids], p[1])  # the others stay alike
    p = frame_draw_probabilities(blink, frames, 0.3, lip_gap=gap, lip_share=0.5)
    assert p[lids].sum() == pytest.approx(0.3) and p[lips].sum() == pytest.approx(0.5)
    shares = draw_shares(p, blink, frames, lip_gap=gap)
    assert shares["lids"][0] == 1 and shares["lips"][0] == 2
    assert shares["lids"][1] == pytest.approx(0.3) and shares["lips"][1] == pytest.approx(0.5)
    # closed lids are 1/9 of the frames: a share of 0.05 asks for fewer draws, which it does not get
    assert share_weights(lids, lips, 0.05, 0.0) == (0.0, 0.0)
    assert frame_draw_probabilities(blink, frames, 0.05) is None
    assert frame_draw_probabilities(blink, frames, 0.0, lip_gap=gap, lip_share=0.0) is None
    with pytest.raises(ValueError, match=r"blink_frame_share must lie in \[0, 1\)"):
        frame_draw_probabilities(blink, frames, 1.0)
    with pytest.raises(ValueError, match="lip gap"):
        frame_draw_probabilities(blink, frames, 0.0, lip_share=0.3)


