"""Speaker and channel adaptation of the features: the per-channel mean over the speech frames of new
speech moved onto the training speech's (cepstral mean normalisation in log-mel terms). An
experiment, measured by benchmarks/motion_ablation.py (its "new_adapted" row): it moved the closure
rate on new speech by -0.11 to +0.05 on the shared Obama clip (ten models), so pdgs-play does not apply it.

Log-mel features carry the microphone, the room and the voice as an additive offset per channel; a
motion generator trained on one 30 s clip learns that offset as part of "speech" and gives another
speaker's /m/ an open mouth. Matching the means removes the offset and leaves the articulation.
Speech frames are those whose energy (the mean of the four log-energy rows, channel 80) is above
the SPEECH_QUANTILE quantile of the clip, so that the share of pauses does not move the mean.
Shapes: features [T, 4, 81] float32 (pdgs.features.compute_features); means [4 * 81] float32.
"""

from __future__ import annotations

import numpy as np

SPEECH_QUANTILE = 0.3  # frames quieter than this share of the clip's frames are pauses
MIN_SPEECH_FRAMES = 25  # one second: fewer and the mean is not measured (no adaptation)
ENERGY_CHANNEL = 80


def speech_frames(features: np.ndarray) -> np.ndarray:
    """[T] bool: the frames above the clip's SPEECH_QUANTILE of energy."""
    f = np.asarray(features, np.float32)
    energy = f[:, :, ENERGY_CHANNEL].mean(1)
    return energy > np.quantile(energy, SPEECH_QUANTILE) if len(f) else np.zeros(0, bool)


def speech_mean(features: np.ndarray) -> np.ndarray | None:
    """[4 * 81] float32: the mean feature row over the speech frames; None with too few of them."""
    f = np.asarray(features, np.float32)
    keep = speech_frames(f)
    if keep.sum() < MIN_SPEECH_FRAMES:
        return None
    return f[keep].reshape(int(keep.sum()), -1).mean(0).astype(np.float32)


def match_speech_mean(features: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
    """features [T, 4, 81] with their speech mean moved onto `reference` [4 * 81] (the training
    speech's); unchanged when there is no reference or too little speech to measure."""
    f = np.asarray(features, np.float32)
    mine = speech_mean(f)
    if reference is None or mine is None:
        return f
    shift = (np.asarray(reference, np.float32) - mine).reshape(1, *f.shape[1:])
    return (f + shift).astype(np.float32)
