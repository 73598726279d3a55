"""The torso's own motion (trainer/torso.py) on synthetic frames with a known motion: the shift in
pixels, its metres at the seeding frame's depth, zeros where no torso shows, the body tracked
through a distractor whose jumps win the global correlation peak, weak peaks and spikes."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from pdgs.trainer import torso

S = 96


@dataclass
class _Camera:
    fx: float = 120.0
    fy: float = 110.0
    cx: float = 47.5
    cy: float = 47.5


class _Clip:
    """What torso_track reads of a dataset: a textured torso (the lower half) that moves by
    shifts [T, 2] px over a still textured plate, the chin at row `chin`."""

    def __init__(self, shifts, chin=48.0, warps=None):
        rng = np.random.default_rng(0)
        self.size, self.n_frames = S, len(shifts)
        self.shifts = np.asarray(shifts, np.float64)
        # [T, 2, 3] the body's motion in pixels (the seeding frame's x is frame t's W x): the shifts'
        # translations unless given
        self.warps = (np.stack([torso.translation(s) for s in self.shifts]) if warps is None
                      else np.asarray(warps, np.float64))
        self._plate = cv2.GaussianBlur(rng.uniform(0, 255, (S, S, 3)).astype(np.float32), (0, 0), 3)
        body = np.zeros((S, S), np.float32)
        body[S // 2 - 6:, 12:S - 12] = 1.0  # shoulders to the bottom
        self._body = body
        self._cloth = cv2.GaussianBlur(rng.uniform(0, 255, (S, S, 3)).astype(np.float32), (0, 0), 1.5)
        lm = np.zeros((len(shifts), 478, 3), np.float32)
        lm[:, torso.CHIN, 1] = chin
        self.landmarks = lm
        self.head_pose = np.repeat(np.eye(4)[None], len(shifts), 0)
        self.head_pose[:, 2, 3] = 0.8

    def _warp(self, img, t):
        return cv2.warpAffine(img, self.warps[t].astype(np.float32), (S, S), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REFLECT)

    def mask(self, kind, t):
        assert kind == "person"
        return (self._warp(self._body, t) * 255).astype(np.uint8)

    def frame(self, t):
        body = self._warp(self._body, t)[..., None]
        return (self._plate * (1 - body) + self._warp(self._cloth, t) * body).clip(0, 255).astype(np.uint8)

    def camera(self, t):
        return _Camera()


def test_a_known_torso_translation_moves_each_point_by_its_pixels_at_its_depth():
    """A body that translates: the track [A | 0] moves a point at depth z by (du z / fx, dv z / fy, 0),
    its linear part the identity but for that (the affine refinement finds no scale or shear)."""
    shifts = np.array([[0, 0], [1, 0.5], [2, -0.5], [3, -1.5], [2.5, -1], [1.5, 0.5], [0.5, 1], [-0.5, 1]])
    clip = _Clip(shifts)
    ref = 2
    got = torso.torso_track(clip, ref)
    assert got.shape == (8, 3, 4) and got.dtype == np.float32
    px = np.stack([got[:, 0, 2] * 120.0, got[:, 1, 2] * 110.0], 1)  # per metre of depth: pixels
    # the median over 5 frames smooths these few frames: compare with the smoothed truth
    want = torso.smooth_shifts(shifts - shifts[ref])
    want = want - want[ref]
    np.testing.assert_allclose(px, want, atol=0.5)  # sub-pixel: phase correlation of a 48-row band
    np.testing.assert_allclose(got[:, :2, :2], np.tile(np.eye(2), (8, 1, 1)), atol=0.02)
    assert np.all(got[:, 2] == [0, 0, 1, 0]) and np.all(got[:, :, 3] == 0)
    np.testing.assert_array_equal(got[ref], np.eye(3, 4))
    bands = [torso.torso_image(clip.frame(t), clip.mask("person", t), 48) for t in range(8)]
    raw, responses = torso.image_shifts(bands, 0, radius=2.0)
    np.testing.assert_allclose(raw, shifts, atol=0.3)  # each frame's own shift, content right / down
    assert np.all(responses > torso.MIN_RESPONSE)


def test_a_known_torso_scale_is_measured_as_the_camera_space_map_of_its_pixels():
    """A body that grows 4 % taller about its shoulder line (the chest leaning in) while moving 1 px
    right: the track's A maps a point so that it projects where the pixel warp moves its pixel,
    which no translation gives; the check reports the affine explaining the bands better."""
    n, ref = 8, 0
    grow = np.linspace(0.0, 0.04, n)
    warps = np.stack([[[1.0, 0.0, 1.0 * i / (n - 1)], [0.0, 1.0 + g, -g * 48.0]] for i, g in enumerate(grow)])
    clip = _Clip(np.zeros((n, 2)), warps=warps)
    fit = torso.torso_fit(clip, ref)
    assert fit.used and fit.affine and fit.affine_error < 0.7 * fit.shifted_error
    want = torso.smooth_shifts(warps)
    cam = _Camera()
    k = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]])
    for t in (3, 6):  # a point of the body at depth 0.8 lands where the warp moves its pixel
        point = np.linalg.inv(k) @ np.array([30.0, 60.0, 1.0]) * 0.8
        moved = fit.track[t, :, :3] @ point + fit.track[t, :, 3]
        pixel = (k @ moved)[:2] / moved[2]
        np.testing.assert_allclose(pixel, want[t] @ [30.0, 60.0, 1.0], atol=0.6)  # ECC: sub-pixel
        assert moved[2] == pytest.approx(0.8)


def test_no_torso_below_the_chin_is_no_motion():
    clip = _Clip(np.array([[0, 0], [3, 2], [5, 1]]), chin=S - 3)
    assert torso.band_start(clip.landmarks[:, torso.CHIN, 1], S) is None
    np.testing.assert_array_equal(torso.torso_track(clip, 0), np.tile(np.eye(3, 4, dtype=np.float32), (3, 1, 1)))


def test_a_band_whose_motion_is_no_translation_leaves_the_torso_fixed():
    """The shoulders move apart (the left half of the band up, the right half down): no single
    shift explains the band, so the check keeps the torso fixed; a translating torso passes it."""
    n = 8
    clip = _Clip(np.zeros((n, 2)))
    half = np.zeros((S, S), bool)
    half[:, : S // 2] = True
    apart = np.linspace(0, 2.5, n)

    def frame(t):  # the left half moved up by apart[t], the right half down
        up = _Clip(np.array([[0, -apart[t]]] * n))
        down = _Clip(np.array([[0, apart[t]]] * n))
        return np.where(half[..., None], up.frame(t), down.frame(t))

    clip.frame = frame
    fit = torso.torso_fit(clip, 0)
    assert not fit.used and fit.moved_error > 0.9 * fit.fixed_error > 0
    np.testing.assert_array_equal(fit.track, np.tile(np.eye(3, 4, dtype=np.float32), (n, 1, 1)))
    moving = torso.torso_fit(_Clip(np.stack([np.linspace(0, 3, n), np.zeros(n)], 1)), 0)
    assert moving.used and moving.moved_error < 0.5 * moving.fixed_error
    assert "follows" in moving.describe() and "stays fixed" in fit.describe()


def bump(cu, cv, height, h=32, w=48):
    """A correlation surface [h, w] with one peak at the shift (cu, cv), shifts modulo its size."""
    v, u = np.mgrid[0:h, 0:w]
    du = (u - cu + w / 2) % w - w / 2
    dv = (v - cv + h / 2) % h - h / 2
    return height * np.exp(-(du ** 2 + dv ** 2) / 3.0)


def test_the_peak_is_searched_near_the_neighbours_shift_with_sub_pixel_precision():
    surface = bump(2.3, -1.2, 0.4) + bump(-15, 10, 0.9)
    du, dv, peak = torso.local_peak(surface, (1.0, -1.0), radius=3.0)
    assert du == pytest.approx(2.3, abs=0.15) and dv == pytest.approx(-1.2, abs=0.15)
    assert 0.3 < peak < 0.45
    du, dv, peak = torso.local_peak(surface, (-14.0, 9.0), radius=3.0)
    assert du == pytest.approx(-15, abs=0.15) and dv == pytest.approx(10, abs=0.15) and peak > 0.85


def test_a_weak_peak_keeps_the_neighbours_shift_and_the_median_removes_a_spike():
    rng = np.random.default_rng(2)
    img = cv2.GaussianBlur(rng.uniform(0, 1, (40, 64)).astype(np.float32), (0, 0), 1.5)
    noise = rng.uniform(0, 1, (40, 64)).astype(np.float32)  # nothing of the reference in it
    m = np.float32([[1, 0, 1.0], [0, 1, 0.0]])
    moved = cv2.warpAffine(img, m, (64, 40), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    shifts, responses = torso.image_shifts([img, moved, noise], 0, radius=2.0)
    assert responses[2] < torso.MIN_RESPONSE <= responses[1]
    np.testing.assert_allclose(shifts[2], shifts[1])
    spiky = np.array([[0, 0], [1, 0], [9, 9], [3, 0], [4, 0]], np.float64)
    assert torso.smooth_shifts(spiky, smooth=1)[2] == pytest.approx([3.0, 0.0])  # median of 1, 9, 3


def test_of_several_peaks_near_the_neighbours_shift_the_one_that_matches_the_images_wins(monkeypatch):
    """local_peaks lists the local maxima within the radius, highest first; overlap_error scores a
    shift over the pixels both images cover, so on a thin band the true shift of a body that moved
    up beats a smaller one (counting the uncovered rows as 0 would favour the smaller shift)."""
    peaks = torso.local_peaks(bump(0, -8, 0.7) + bump(1, -16, 0.6), (0.0, -12.0), radius=5.0, count=4)
    assert [(round(a), round(b)) for a, b, _ in peaks[:2]] == [(0, -8), (1, -16)]
    assert peaks[0][2] > peaks[1][2]
    rng = np.random.default_rng(3)
    ref = cv2.GaussianBlur(rng.uniform(0, 1, (40, 96)).astype(np.float32), (0, 0), 2.0)
    up = cv2.warpAffine(ref, np.float32([[1, 0, 0], [0, 1, -16]]), (96, 40), flags=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REFLECT)  # the body 16 px up in a 40-row band
    assert torso.overlap_error(up, ref, (0, -16)) < 1e-3 < torso.overlap_error(up, ref, (0, -8))
    # image_shifts picks it even where the decoy's peak is higher (a striped tie's, on the Obama clip)
    frames = [ref, up]
    surface = bump(0, -8, 0.7) + bump(0, -16, 0.6)
    monkeypatch.setattr(torso, "correlation", lambda spectrum, img, window: surface if img is up else bump(0, 0, 1))
    shifts, responses = torso.image_shifts(frames, 0, radius=20.0)
    assert shifts[1] == pytest.approx([0, -16], abs=0.2) and responses[1] == pytest.approx(0.6, abs=0.05)


# -- the track refined on the avatar's renders ---------------------------------------------------------
def _grey(img):
    return img.astype(np.float32).mean(-1) / 255.0


def _displacement(warp, mask):
    """How far a warp [2, 3] moves each pixel x of the mask [S, S] (> 0: in) -> |W x - x| [M] px."""
    ys, xs = np.nonzero(mask > 0)
    x = np.stack([xs, ys, np.ones_like(xs)], 1).astype(np.float64)
    return np.linalg.norm(x @ np.asarray(warp).T - x[:, :2], axis=1)


def test_the_residual_warp_from_a_render_to_the_real_frame_is_recovered_below_the_chin():
    """A render whose torso is off by a known affine warp W (real(x) = rendered(W x)): ECC over the
    person below the chin gives W back; the face hull and the rows above the chin are left out."""
    clip = _Clip(np.zeros((1, 2)))
    rendered = clip.frame(0)
    true = np.array([[1.01, 0.004, 0.6], [-0.004, 0.99, 1.0]])
    real = cv2.warpAffine(rendered, true, (S, S), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REFLECT)
    face = np.zeros((S, S), np.uint8)
    face[30:56, 36:60] = 255
    person = cv2.warpAffine(clip.mask("person", 0), true, (S, S), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    mask = torso.refine_mask(person, face, 48)  # the real frame's person
    assert not mask[:48].any() and not mask[48:56, 36:60].any() and mask[60:, 20:76].all()
    got = torso.residual_warp(_grey(real), _grey(rendered), mask)
    assert 0.8 < _displacement(true, mask).mean() and _displacement(true, mask).max() < torso.MAX_RESIDUAL * S
    # |got x - true x|, px: 0.003 with the mask on the real frame; 0.13-0.5 with it on the render,
    # where the iterates wander (torso.residual_warp)
    assert _displacement(np.eye(2, 3) + got - true, mask).mean() < 0.02
    # ECC read the mask's box, whose corner is not the frame's: a warp not taken back to frame
    # coordinates would be off by (A - I) o, 0.4 px here
    x0, y0, _, _ = torso.ecc_box(mask)
    assert y0 > 20 and np.abs((true[:, :2] - np.eye(2)) @ [x0, y0]).max() > 0.3


def test_ecc_reads_the_mask_box_widened_by_the_largest_accepted_motion_and_the_smoothing():
    mask = np.zeros((S, S), np.uint8)
    mask[40:50, 30:60] = 255
    m = int(np.ceil(torso.MAX_RESIDUAL * S)) + 2 * torso.ECC_BLUR  # 3 + 10 px at 96
    assert torso.ecc_box(mask) == (30 - m, 40 - m, 60 + m, 50 + m)
    mask[:] = 0
    mask[90:, 0:5] = 255  # at the frame's corner: clipped to it
    assert torso.ecc_box(mask) == (0, 90 - m, 5 + m, S)
    assert torso.ecc_box(np.zeros((S, S), np.uint8)) is None


def test_a_failed_or_implausible_alignment_leaves_the_track_as_it_is():
    clip = _Clip(np.zeros((1, 2)))
    rendered = clip.frame(0)
    mask = torso.refine_mask(clip.mask("person", 0), np.zeros((S, S), np.uint8), 48)
    far = np.float32([[1, 0, 0], [0, 1, 0.06 * S]])  # 6 px down: beyond MAX_RESIDUAL x S
    real = cv2.warpAffine(rendered, far, (S, S), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REFLECT)
    assert _displacement(far, mask).min() > torso.MAX_RESIDUAL * S
    assert np.array_equal(torso.residual_warp(_grey(real), _grey(rendered), mask), np.eye(2, 3))
    empty = np.zeros((S, S), np.uint8)
    assert np.array_equal(torso.residual_warp(_grey(real), _grey(rendered), empty), np.eye(2, 3))


def test_the_corrected_track_moves_each_projected_point_by_the_inverse_residual_at_its_depth():
    cam = _Camera()
    k = torso.intrinsics(cam)
    track = np.zeros((2, 3, 4))
    track[:, :, :3] = np.eye(3)
    track[1, :, :3] += [[0.01, -0.02, 0.0], [0.015, 0.0, 0.01], [0.0, 0.0, 0.0]]
    track[1, :, 3] = [0.01, -0.004, 0.0]
    residual = np.array([np.eye(2, 3), [[1.01, 0.0, 1.2], [0.005, 0.98, -0.7]]])
    out = torso.corrected_track(track, residual, k)
    np.testing.assert_allclose(out[0], track[0], atol=1e-6)
    rng = np.random.default_rng(1)
    points = np.c_[rng.uniform(-0.2, 0.2, (20, 2)), rng.uniform(0.6, 1.2, 20)]

    def pixels(a):
        moved = points @ a[:, :3].T + a[:, 3]
        return moved[:, :2] / moved[:, 2:] * [cam.fx, cam.fy] + [cam.cx, cam.cy], moved[:, 2]

    before, depth = pixels(track[1])
    after, depth_after = pixels(out[1].astype(np.float64))
    inverse = np.linalg.inv(np.vstack([residual[1], [0, 0, 1]]))
    np.testing.assert_allclose(after, before @ inverse[:2, :2].T + inverse[:2, 2], atol=1e-4)
    np.testing.assert_allclose(depth_after, depth, atol=1e-6)
