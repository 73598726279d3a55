"""The LFM gate per phone class: whether the gate goes with the phonemes (the paper's figure of the
mean gate over time against the phonemes), not only how open it is on average. Torch-free.

Shapes: gate [T] float (each frame's mean gate activation, 0-1), tokens [T] int (the frames'
phoneme ids, pdgs.phonemes) -> {"mean", "std", and one mean per GATE_CLASSES class}.
"""

from __future__ import annotations

import numpy as np

from pdgs.phonemes import OPEN_VOWELS, phone_to_id

# class -> its phones; the gate's mean over each class's frames
GATE_CLASSES = {"bilabial": ("P", "B", "M"), "labiodental": ("F", "V"), "rounded": ("UW", "OW", "W"),
                "open_vowel": OPEN_VOWELS, "silence": ("SIL", "SP")}


def gate_by_class(gate, tokens) -> dict:
    """-> {"mean": over frames, "std": over frames, CLASS: mean over that class's frames (None
    without such frames)} for gate [T] and tokens [T]."""
    g = np.asarray(gate, np.float64).reshape(-1)
    tok = np.asarray(tokens).reshape(-1)
    if g.shape != tok.shape:
        raise ValueError(f"gate and tokens must have the same length, got {g.shape} and {tok.shape}")
    out = {"mean": float(g.mean()) if len(g) else None, "std": float(g.std()) if len(g) else None}
    for name, phones in GATE_CLASSES.items():
        on = np.isin(tok, [phone_to_id(p) for p in phones])
        out[name] = float(g[on].mean()) if on.any() else None
    return out
