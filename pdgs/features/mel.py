"""The audio features the model is driven by, identical in training and playing: log-mel and
log-energy rows, four per 25 fps video frame (definition in docs/dataset-format.md)."""

from __future__ import annotations

import math

import numpy as np

from pdgs.timebase import FPS, SAMPLE_RATE

FEATURE_VERSION = 1
N_MELS = 80
WIN = 400  # 25 ms
HOP = 160  # 10 ms
N_FFT = 512
ROWS_PER_FRAME = SAMPLE_RATE // FPS // HOP  # 4
N_CHANNELS = N_MELS + 1  # 80 log-mel + log-energy
FMIN, FMAX = 20.0, 7600.0
LOG_FLOOR = 1e-6


def _hz_to_mel(f):
    return 2595.0 * np.log10(1.0 + np.asarray(f, np.float64) / 700.0)


def _mel_to_hz(m):
    return 700.0 * (10.0 ** (np.asarray(m, np.float64) / 2595.0) - 1.0)


def mel_filterbank() -> np.ndarray:
    """HTK-mel triangular filters, peak 1, shape [N_MELS, N_FFT // 2 + 1] float32."""
    freqs = np.arange(N_FFT // 2 + 1) * SAMPLE_RATE / N_FFT
    edges = _mel_to_hz(np.linspace(_hz_to_mel(FMIN), _hz_to_mel(FMAX), N_MELS + 2))
    lo, mid, hi = edges[:-2, None], edges[1:-1, None], edges[2:, None]
    up = (freqs[None] - lo) / (mid - lo)
    down = (hi - freqs[None]) / (hi - mid)
    return np.maximum(0.0, np.minimum(up, down)).astype(np.float32)


_FB = None


def n_frames_for(n_samples: int) -> int:
    """Video frames that `n_samples` of 16 kHz audio cover (a partial last frame counts)."""
    return math.ceil(n_samples / (SAMPLE_RATE // FPS))


def compute_features(audio_16k_mono: np.ndarray, n_frames: int | None = None) -> np.ndarray:
    """Features per 25 fps video frame, shape [T, 4, 81] float32.

    Row r of frame t is the 25 ms Hann window centred at t*0.04 + 0.005 + 0.01*r seconds, so the four
    rows sit symmetrically around the frame's centre time (t + 0.5) / 25. Channels 0..79: ln(mel power
    + 1e-6) with samples in [-1, 1]; channel 80: ln(mean squared sample in the window + 1e-6). Audio
    outside [0, N) counts as silence. T defaults to ceil(N / 640); pass n_frames to pad or cut."""
    x = np.asarray(audio_16k_mono, np.float32)
    if x.ndim != 1:
        raise ValueError(f"compute_features wants mono audio of shape [N], got {x.shape}")
    t = n_frames_for(x.size) if n_frames is None else int(n_frames)
    n_rows = t * ROWS_PER_FRAME
    if t == 0:
        return np.zeros((0, ROWS_PER_FRAME, N_CHANNELS), np.float32)
    # window r starts at 160 r + 80 - 200 = 160 r - 120 in the original signal
    left = WIN // 2 - HOP // 2
    need = (n_rows - 1) * HOP + WIN
    padded = np.zeros(need, np.float32)
    src = x[: max(0, need - left)]
    padded[left:left + src.size] = src
    frames = np.lib.stride_tricks.as_strided(
        padded, shape=(n_rows, WIN), strides=(padded.strides[0] * HOP, padded.strides[0]), writeable=False)
    out = np.empty((n_rows, N_CHANNELS), np.float32)
    for a in range(0, n_rows, ROW_BLOCK):  # in blocks: memory flat in the audio's length
        out[a:a + ROW_BLOCK] = window_rows(frames[a:a + ROW_BLOCK])
    return out.reshape(t, ROWS_PER_FRAME, N_CHANNELS)


ROW_BLOCK = 2048  # feature rows per block (~20 s of audio)


def window_rows(frames: np.ndarray) -> np.ndarray:
    """Feature rows [n, 81] float32 of analysis windows [n, 400] float32 (the samples of each row's
    25 ms window, silence outside the audio)."""
    global _FB
    win = np.hanning(WIN + 2)[1:-1].astype(np.float32)  # symmetric Hann without its two zero end points
    spec = np.fft.rfft(frames * win, n=N_FFT, axis=1)
    power = (spec.real ** 2 + spec.imag ** 2).astype(np.float32)
    if _FB is None:
        _FB = mel_filterbank()
    mel = power @ _FB.T
    energy = np.mean(frames.astype(np.float32) ** 2, axis=1, keepdims=True)
    return np.log(np.concatenate([mel, energy], axis=1) + LOG_FLOOR).astype(np.float32)


def feature_info() -> dict:
    """The definition, recorded beside stored features so that a reader can check it matches."""
    return {
        "feature_version": FEATURE_VERSION, "sample_rate": SAMPLE_RATE, "fps": FPS,
        "rows_per_frame": ROWS_PER_FRAME, "channels": N_CHANNELS, "n_mels": N_MELS,
        "window": WIN, "hop": HOP, "n_fft": N_FFT, "fmin": FMIN, "fmax": FMAX, "log_floor": LOG_FLOOR,
        "shape": "[T, 4, 81]",
    }
