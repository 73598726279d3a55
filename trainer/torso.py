"""The torso's own motion (issue 11): how far the shoulders and clothes below the chin moved in each
frame since the seeding frame, measured on the dataset's frames, as the camera-space affine map that
the static Gaussians follow (each by 1 - its follow weight; docs/training.md "Posing").

The head pose does not carry it: on the shared Obama clip the collar moves by up to 17 px (of 256)
against the seeding frame while the head turns and sways, and static Gaussians averaged over all
those positions blur the collar and let the shirt show at the neck.

Measure, per frame t (numpy and OpenCV, no torch):
  band     the rows from the clip's median chin row (mediapipe point 152) to the bottom; fewer than
           MIN_BAND x S rows: no torso to measure, all zeros
  image    the grey frame times its person mask, over the band (the plate is still, the person's
           silhouette moves with the body; cutting the face hull out measured worse: its moving
           edge wins the correlation)
  shift    the phase correlation surface (numpy FFT, Hann window) of frame t against the seeding
           frame, and its peak **near the neighbouring frame's shift** (within MAX_STEP x S px),
           tracked outward from the seeding frame (shift 0) both ways: of the CANDIDATES highest
           local maxima there, the one whose shift brings the band closest to the seeding frame's
           (mean absolute difference over the pixels both cover). The highest alone is not enough:
           on the Obama clip a striped tie puts a second peak 9 px from the true shift that won in
           frames 4-20 (-8 px where the body was 17 px up: the avatar's collar then trained 9 px
           off and a skin-coloured patch covered it in the first second pdgs-play shows); sub-pixel by a parabola
           through the peak and its neighbours: (du, dv) px, frame t's content moved right and
           down by that. The global peak is not trusted: on the shared Andrew clip it jumps
           between +17 and -17 px for 55 frames (his hands in the band), which the body cannot do
           in 1/30 s. Frames whose local peak is weaker than MIN_RESPONSE keep the neighbour's
           shift (and are not a step for the next frame)
  affine   the shift refined to an affine warp W [2, 3] of the band (ECC, cv2.findTransformECC, from
           the shift): the seeding frame's band at x is frame t's at W x. Shoulders that roll and a
           chest that leans change the band's scale and shear, which no translation gives (on the
           Obama clip's test frames, warping the tracked render's torso onto the real one by an
           affine gained 4.1 dB of torso PSNR, by a translation 1.8 dB). A warp whose linear part
           differs from the identity by more than MAX_LINEAR, or that fails, keeps the translation
  smooth   a running median over 2 x SMOOTH + 1 frames of each warp entry (tracking noise, not the
           body's motion)
  check    every band moved back by its shift against the seeding frame's band: the mean absolute
           difference with the shifts and without (the fixed torso). Unless the shifts lower it by
           MIN_GAIN, the band's motion is not one the static Gaussians could follow, and the track
           is the identity: on the shared Andrew clip (a plain shirt below a thin band; the
           neck, turning with the head, and the shoulders' outline are what correlates) the shifts
           raise it from 0.047 to 0.064; on the Obama clip they lower it from 0.070 to 0.051
  camera   the warp in full-frame pixels H [3, 3] (last row 0 0 1) as the camera-space map of a
           point X: A X with A = K^-1 H K (K the seeding frame's intrinsics): every point keeps its
           depth and lands where H moves its pixel. The track is [A | 0] [T, 3, 4]; a translation
           (du, dv) moves a point at depth z by (du z / fx, dv z / fy, 0)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pdgs.torso_mask import torso_mask
from pdgs.torso_motion import identity_track

CHIN = 152  # mediapipe face mesh: the chin's lowest point
MIN_BAND = 0.08  # of the frame size: a thinner band has no torso to measure
MIN_RESPONSE = 0.05  # phase correlation peaks weaker than this are not trusted
MAX_STEP = 0.02  # of the frame size: the most the torso moves between two frames (5 px at 256)
CANDIDATES = 4  # local correlation maxima near the neighbour's shift that are compared on the images
SMOOTH = 2  # running median half width, frames
MIN_GAIN = 0.1  # the shifts must explain this share of the band's difference to the seeding frame
THRESHOLD = 128  # mask pixels >= this are in
MAX_LINEAR = 0.08  # an affine warp's linear part may differ from the identity by this much per entry
ECC_CRITERIA = (3, 60, 1e-5)  # cv2.TERM_CRITERIA_COUNT | EPS, iterations, epsilon
ECC_BLUR = 5  # the Gaussian filter ECC smooths both bands with, px


def band_start(chin_rows: np.ndarray, size: int) -> int | None:
    """The first row of the torso band from the chin rows [T] (pixels); None when too thin."""
    y0 = min(size, max(0, int(np.floor(np.median(np.asarray(chin_rows, np.float64))))))
    return y0 if size - y0 >= MIN_BAND * size else None


def torso_image(frame: np.ndarray, person: np.ndarray, y0: int) -> np.ndarray:
    """frame [S, S, 3] uint8, person mask [S, S] uint8 -> [S - y0, S] float32: the grey person
    below row y0 (the plate black)."""
    grey = frame.astype(np.float32).mean(-1) / 255.0
    return (grey * (person >= THRESHOLD))[y0:]


def _spectrum(img: np.ndarray, window: np.ndarray) -> np.ndarray:
    return np.fft.rfft2((img - img.mean()) * window)


def correlation(reference_spectrum: np.ndarray, img: np.ndarray, window: np.ndarray) -> np.ndarray:
    """The phase correlation surface [H, W] of img [H, W] against the reference whose
    _spectrum(reference, window) is given: its value at (dv, du) (indices modulo H, W) is high where
    img is the reference moved by (du, dv)."""
    cross = _spectrum(img, window) * np.conj(reference_spectrum)
    cross /= np.maximum(np.abs(cross), 1e-12)
    return np.fft.irfft2(cross, s=img.shape)


def _parabola(lo: float, mid: float, hi: float) -> float:
    """The offset in (-0.5, 0.5) of a parabola's peak through three samples at -1, 0, 1."""
    den = lo - 2.0 * mid + hi
    return 0.0 if den >= 0 else float(np.clip(0.5 * (lo - hi) / den, -0.5, 0.5))


def local_peaks(surface: np.ndarray, near: tuple[float, float], radius: float,
                count: int = 1) -> list[tuple[float, float, float]]:
    """The `count` highest local maxima of the correlation surface [H, W] within `radius` px of the
    shift `near` (du, dv), highest first -> [(du, dv, value)]; sub-pixel by a parabola along each
    axis. Always at least one: the window's highest point."""
    h, w = surface.shape
    r = int(np.ceil(radius))
    cu, cv = int(round(near[0])), int(round(near[1]))
    du = np.arange(cu - r - 1, cu + r + 2)  # one more on each side: the maxima test sees their neighbours
    dv = np.arange(cv - r - 1, cv + r + 2)
    values = surface[np.ix_(dv % h, du % w)]
    inside = (du[None, :] - near[0]) ** 2 + (dv[:, None] - near[1]) ** 2 <= radius ** 2
    inner = values[1:-1, 1:-1]
    is_max = np.ones_like(inner, bool)
    for sv in (-1, 0, 1):
        for su in (-1, 0, 1):
            if sv or su:
                is_max &= inner >= values[1 + sv:values.shape[0] - 1 + sv, 1 + su:values.shape[1] - 1 + su]
    keep = inside[1:-1, 1:-1]
    best = np.where(keep, inner, -np.inf)
    top = np.unravel_index(int(np.argmax(best)), best.shape)  # the window's highest point (maybe on its rim)
    picks = [top] + [ij for ij in zip(*np.nonzero(keep & is_max), strict=True) if ij != top]
    picks = sorted(picks, key=lambda ij: -inner[ij])[:max(1, count)]
    out = []
    for iv, iu in picks:
        u, v = int(du[iu + 1]), int(dv[iv + 1])
        peak = float(surface[v % h, u % w])
        fu = _parabola(surface[v % h, (u - 1) % w], peak, surface[v % h, (u + 1) % w])
        fv = _parabola(surface[(v - 1) % h, u % w], peak, surface[(v + 1) % h, u % w])
        out.append((u + fu, v + fv, peak))
    return out


def local_peak(surface: np.ndarray, near: tuple[float, float], radius: float) -> tuple[float, float, float]:
    """The highest point of the correlation surface [H, W] within `radius` px of the shift `near`
    (du, dv) -> (du, dv, its value); sub-pixel by a parabola along each axis."""
    return local_peaks(surface, near, radius)[0]


def translation(shift) -> np.ndarray:
    """(du, dv) px -> the warp [2, 3] float64 that moves by it."""
    return np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])


def _moved_back(img: np.ndarray, shift) -> np.ndarray:
    """img [H, W] moved back by shift (du, dv) px or by a warp [2, 3] (the reference's x is img's at
    W x): the reference's view of it (bilinear; uncovered pixels 0)."""
    h, w = img.shape
    warp = np.asarray(shift, np.float64)
    warp = warp if warp.shape == (2, 3) else translation(warp)
    return cv2.warpAffine(img, warp.astype(np.float32), (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def refine_affine(reference: np.ndarray, img: np.ndarray, shift) -> np.ndarray:
    """The band img [H, W]'s affine warp against the reference band [H, W] -> W [2, 3] float64 (the
    reference's x is img's W x), refined by ECC from the translation `shift` (du, dv); the
    translation when ECC fails or leaves the identity by more than MAX_LINEAR."""
    start = translation(shift)
    try:
        _, warp = cv2.findTransformECC(reference.astype(np.float32), img.astype(np.float32),
                                       start.astype(np.float32), cv2.MOTION_AFFINE, ECC_CRITERIA, None, ECC_BLUR)
    except cv2.error:  # no convergence (a band with too little texture)
        return start
    warp = warp.astype(np.float64)
    if not np.all(np.isfinite(warp)) or np.abs(warp[:, :2] - np.eye(2)).max() > MAX_LINEAR:
        return start
    return warp


def overlap_error(img: np.ndarray, reference: np.ndarray, shift) -> float:
    """The mean absolute difference of img [H, W] moved back by shift (du, dv) px to the reference,
    over the pixels both cover (a larger shift uncovers more rows of a thin band; they do not count)."""
    valid = _moved_back(np.ones_like(img), shift) > 0.999
    return float(np.abs(_moved_back(img, shift) - reference)[valid].mean()) if valid.any() else float("inf")


def image_shifts(images, reference_index: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Band images (a sequence of [H, W] float32) against images[reference_index] -> (shifts [T, 2]
    px (du, dv): the image's content moved right / down by that, peak responses [T]), each frame's
    peak searched within `radius` px of its neighbour's toward the reference (tracked outward from
    the reference, where the shift is 0): of the CANDIDATES highest local maxima there, the one
    whose shift moves the image back closest to the reference (overlap_error); a weak peak
    (< MIN_RESPONSE) keeps the neighbour's shift."""
    n = len(images)
    reference = images[reference_index]
    window = cv2.createHanningWindow((reference.shape[1], reference.shape[0]), cv2.CV_64F)
    spectrum = _spectrum(reference, window)  # once: every frame is correlated against it
    shifts = np.zeros((n, 2), np.float64)
    responses = np.ones(n, np.float64)
    for order in (range(reference_index, n), range(reference_index - 1, -1, -1)):
        near = (0.0, 0.0)  # the reference's own shift
        for t in order:
            peaks = local_peaks(correlation(spectrum, images[t], window), near, radius, CANDIDATES)
            du, dv, peak = min(peaks, key=lambda p: overlap_error(images[t], reference, p[:2]))
            responses[t] = peak
            if peak >= MIN_RESPONSE:
                near = (du, dv)
            shifts[t] = near
    return shifts, responses


def smooth_shifts(shifts: np.ndarray, smooth: int = SMOOTH) -> np.ndarray:
    """[T, ...] shifts (or warps) -> a running median of 2 smooth + 1 frames, entry by entry
    (edges: the window shrinks)."""
    shifts = np.asarray(shifts, np.float64)
    out = np.empty_like(shifts)
    for i in range(len(shifts)):
        out[i] = np.median(shifts[max(0, i - smooth):i + smooth + 1], axis=0)
    return out


def shifted_back_error(bands, reference_index: int, shifts: np.ndarray) -> float:
    """The mean absolute difference of every band [H, W] moved back by its shift (shifts [T, 2] px,
    or warps [T, 2, 3]) to the reference band (uncovered pixels count as 0)."""
    reference = bands[reference_index]
    errors = [np.abs(_moved_back(img, shift) - reference).mean()
              for img, shift in zip(bands, np.asarray(shifts, np.float64), strict=True)]
    return float(np.mean(errors))


def paired_errors(bands, reference_index: int, warps_a: np.ndarray, warps_b: np.ndarray) -> tuple[float, float]:
    """The mean absolute difference to the reference band of every band moved back by warps_a
    [T, 2, 3] and by warps_b, each over the pixels that both moves cover (a scaled band uncovers
    rows at its edge, which must not count against it)."""
    reference = bands[reference_index]
    out_a, out_b = [], []
    for img, a, b in zip(bands, warps_a, warps_b, strict=True):
        ones = np.ones_like(img)
        valid = (_moved_back(ones, a) > 0.999) & (_moved_back(ones, b) > 0.999)
        if valid.any():
            out_a.append(np.abs(_moved_back(img, a) - reference)[valid].mean())
            out_b.append(np.abs(_moved_back(img, b) - reference)[valid].mean())
    return (float(np.mean(out_a)), float(np.mean(out_b))) if out_a else (0.0, 0.0)


@dataclass
class TorsoFit:
    track: np.ndarray  # [T, 3, 4] float32 camera-space [A | s] since the seeding frame (identity: not used)
    fixed_error: float  # the bands' difference to the seeding frame's, the torso fixed
    moved_error: float  # the same, each band moved back by its shift
    used: bool  # the shifts lowered it by MIN_GAIN
    affine_error: float = 0.0  # each band moved back by its affine warp, over the pixels both moves cover
    shifted_error: float = 0.0  # ... and by its shift, over the same pixels
    affine: bool = False  # the affine warps explained the bands better than the shifts: the track has them

    def describe(self) -> str:
        verdict = "follows the frames" if self.used else "stays fixed (its motion is not a translation)"
        text = (f"the torso {verdict}: the band's difference to the seeding frame {self.fixed_error:.3f} "
                f"fixed, {self.moved_error:.3f} moved back by its shifts")
        if self.used:
            text += (f"; where both cover, {self.shifted_error:.3f} by the shifts, {self.affine_error:.3f} by "
                     f"affine warps ({'used' if self.affine else 'not used'})")
        return text


def torso_fit(ds, reference_frame: int) -> TorsoFit:
    """The dataset's torso motion since `reference_frame`, with its check (the module docstring)."""
    size = int(ds.size)
    n = int(ds.n_frames)
    y0 = band_start(np.asarray(ds.landmarks)[:, CHIN, 1], size)
    if y0 is None:
        return TorsoFit(identity_track(n), 0.0, 0.0, False)
    bands = [torso_image(ds.frame(t), ds.mask("person", t), y0) for t in range(n)]
    shifts, _ = image_shifts(bands, reference_frame, MAX_STEP * size)
    px = smooth_shifts(shifts)
    px = px - px[reference_frame]  # the seeding frame is where the static Gaussians are
    fixed = shifted_back_error(bands, reference_frame, np.zeros_like(px))
    moved = shifted_back_error(bands, reference_frame, px)
    if not moved <= (1.0 - MIN_GAIN) * fixed:
        return TorsoFit(identity_track(n), fixed, moved, False)
    reference = bands[reference_frame]
    shifts = np.stack([translation(s) for s in px])
    warps = smooth_shifts(np.stack([refine_affine(reference, bands[t], px[t]) for t in range(n)]))
    warps[reference_frame] = translation((0.0, 0.0))
    affine_error, shifted_error = paired_errors(bands, reference_frame, warps, shifts)
    affine = affine_error < shifted_error  # else the translations: the affine explains the bands worse
    return TorsoFit(camera_track(warps if affine else shifts, y0, ds.camera(reference_frame)), fixed, moved,
                    True, affine_error, shifted_error, affine)


def intrinsics(cam) -> np.ndarray:
    """A camera's (fx, fy, cx, cy) -> K [3, 3] float64."""
    return np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])


def camera_track(warps: np.ndarray, y0: int, cam) -> np.ndarray:
    """Band warps [T, 2, 3] (band rows from y0) -> the camera-space torso motion [T, 3, 4] float32
    [A | 0], A = K^-1 H K with H the warp in full-frame pixels and K the camera's intrinsics."""
    to_band = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
    k = intrinsics(cam)
    out = np.zeros((len(warps), 3, 4))
    for i, w in enumerate(np.asarray(warps, np.float64)):
        h = np.linalg.inv(to_band) @ np.vstack([w, [0.0, 0.0, 1.0]]) @ to_band  # full-frame pixels
        out[i, :, :3] = np.linalg.inv(k) @ h @ k
    return out.astype(np.float32)


def torso_track(ds, reference_frame: int) -> np.ndarray:
    """The dataset's torso motion since `reference_frame` -> [T, 3, 4] float32 camera-space [A | s]
    (the identity when the frames show no torso below the chin, or its motion is not one to follow)."""
    return torso_fit(ds, reference_frame).track


# -- the track refined on the avatar's own renders ---------------------------------------------------
# The band against the seeding frame measures the torso only as well as the frames' content lets a
# correlation see it (the tie's stripes, the neck turning with the head, the silhouette). Once Stage 1
# has an avatar, its render of each frame shows where the track puts the torso; the affine warp that
# brings that render's band onto the real frame's is what the track still misses. On the shipped Obama
# avatar, moving the static Gaussians by it (one pass, no bound, through the player) raised the tracked
# render's torso PSNR on the test split 27.10 -> 27.82 dB and on training frames 300-367 23.91 -> 26.20
# dB; in training, docs/training.md "Refined on the avatar's own renders".
MAX_RESIDUAL = 0.03  # of the frame size: a residual translation beyond it is a failed alignment


def refine_mask(person: np.ndarray, face: np.ndarray, y0: int) -> np.ndarray:
    """uint8 masks [S, S] -> [S, S] uint8 (255 in): the torso of pdgs-eval's torso PSNR (the person
    outside the face hull dilated by 2 % of S: the jaw and the chin move with the head, not with the
    torso; pdgs.torso_mask) below row y0."""
    m = torso_mask(person, face)
    m[:y0] = False
    return m.astype(np.uint8) * 255


def ecc_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """The part of an [S, S] frame that ECC reads for a mask: its pixels' bounding box widened by
    MAX_RESIDUAL x S (about the furthest an accepted warp moves them) plus twice ECC_BLUR (the
    smoothing and the gradients read that far), clipped to the frame -> (x0, y0, x1, y1) half-open;
    None for an empty mask."""
    ys, xs = np.nonzero(mask > 0)
    if ys.size == 0:
        return None
    h, w = mask.shape
    m = int(np.ceil(MAX_RESIDUAL * max(h, w))) + 2 * ECC_BLUR
    return (max(0, int(xs.min()) - m), max(0, int(ys.min()) - m),
            min(w, int(xs.max()) + 1 + m), min(h, int(ys.max()) + 1 + m))


def residual_warp(real: np.ndarray, rendered: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Grey images [S, S] float32 in [0, 1] and a uint8 mask [S, S] of the real frame -> W [2, 3]
    float64 with real(x) = rendered(W x) over the mask (ECC, affine, from the identity): the
    rendered content at W x belongs at x. The identity when ECC fails, or W leaves it by more than
    MAX_LINEAR in its linear part or by more than MAX_RESIDUAL x S in its translation (W's last
    column: the motion of the frame's top-left corner, so a warp that scales or shears much about
    the band is refused too; a bound on the motion of the mask's pixels instead is untried in
    training).

    The mask selects the real frame's pixels (ECC's template mask; the render is valid everywhere).
    Given as the render's mask instead (as before 2026-12-24), ECC warps it with each iterate, the
    pixels it sums over jump as the warp moves, and the iterates wander: on the synthetic band of
    tests/trainer/test_torso.py 0.13-0.5 px off the true warp by the crop and the iteration count
    (now 0.003 px), on the Obama clip's renders 0.18 px (median) from this estimate at a lower
    correlation over the mask. ECC runs on the mask's `ecc_box` only, its warp taken back to frame
    coordinates (the same warp as on the whole frame to 0.035 px; the torso band and the head are
    each about a quarter of the frame; docs/training.md "The track passes' mask")."""
    eye = np.eye(2, 3)
    box = ecc_box(mask)
    if box is None:
        return eye
    x0, y0, x1, y1 = box
    cut = np.s_[y0:y1, x0:x1]
    valid = np.full((y1 - y0, x1 - x0), 255, np.uint8)
    try:
        _, warp = cv2.findTransformECCWithMask(
            np.ascontiguousarray(real[cut], np.float32), np.ascontiguousarray(rendered[cut], np.float32),
            np.ascontiguousarray(mask[cut], np.uint8), valid, eye.astype(np.float32), cv2.MOTION_AFFINE,
            ECC_CRITERIA, ECC_BLUR)
    except cv2.error:
        return eye
    warp = warp.astype(np.float64)
    # back to frame coordinates: x = c + o (o the box's corner), rendered(W_c c + o) = rendered(W x)
    # for W = [A | b_c + o - A o]
    o = np.array([x0, y0], np.float64)
    warp[:, 2] += o - warp[:, :2] @ o
    return warp if plausible_residual(warp, real.shape[0]) else eye


def plausible_residual(warp: np.ndarray, size: int) -> bool:
    """Whether a residual warp W [2, 3] of an [size, size] frame is used: finite, its linear part
    within MAX_LINEAR of the identity per entry, its last column (the motion of the frame's top-left
    corner) within MAX_RESIDUAL x size."""
    return bool(np.all(np.isfinite(warp)) and np.abs(warp[:, :2] - np.eye(2)).max() <= MAX_LINEAR
                and np.abs(warp[:, 2]).max() <= MAX_RESIDUAL * size)


def corrected_track(track: np.ndarray, residuals: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """The camera-space track [T, 3, 4] [A | s] moved by each frame's residual pixel warp [T, 2, 3]
    (residual_warp: real(x) = rendered(W x)) -> [T, 3, 4] float32 [C A | C s], C = K^-1 W^-1 K with K
    [3, 3] the render's intrinsics: every point keeps its depth and its pixel moves by W^-1."""
    k = np.asarray(intrinsics, np.float64)
    out = np.empty((len(track), 3, 4))
    for i, (a, w) in enumerate(zip(np.asarray(track, np.float64), np.asarray(residuals, np.float64), strict=True)):
        c = np.linalg.inv(k) @ np.linalg.inv(np.vstack([w, [0.0, 0.0, 1.0]])) @ k
        out[i] = c @ a
    return out.astype(np.float32)
