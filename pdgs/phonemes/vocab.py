"""The phone vocabulary: the 39 ARPAbet phones without stress, silence and short pause, with fixed ids."""

from __future__ import annotations

import re

ARPABET = (
    "AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F", "G", "HH", "IH",
    "IY", "JH", "K", "L", "M", "N", "NG", "OW", "OY", "P", "R", "S", "SH", "T", "TH", "UH", "UW", "V",
    "W", "Y", "Z", "ZH",
)
SIL = "SIL"
SP = "SP"
# id 0 is silence so that a zero-initialised token array reads as "nothing said"
PHONES = (SIL, *ARPABET, SP)
VOCAB_SIZE = len(PHONES)  # 41
VOCAB_VERSION = 1
_ID = {p: i for i, p in enumerate(PHONES)}
BILABIALS = ("P", "B", "M")
# the vowels the mouth opens for (pdgs-eval's open-vowel gap; the motion losses' open-vowel weight)
OPEN_VOWELS = ("AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER", "EY", "OW", "OY")

# labels other tools write for silence / pauses / noise
_SILENCE = {"", "SIL", "SILENCE", "<SIL>", "SIL0", "<S>", "</S>", "SPN", "NSN", "+NSN+", "+SPN+", "NOISE",
            "+BREATH+", "+COUGH+", "+LAUGH+", "+UM+", "+UH+", "+SMACK+", "<UNK>"}
_PAUSE = {"SP", "<SP>", "PAU", "SHORT_PAUSE"}


def normalize_phone(label: str) -> str:
    """Map a phone label from any source (stress digits, lower case, MFA/pocketsphinx silences) to PHONES."""
    p = re.sub(r"[0-9]", "", label.strip().upper())
    if p in _ID:
        return p
    if p in _PAUSE:
        return SP
    if p in _SILENCE or p.startswith("+") or p.startswith("<"):
        return SIL
    if p == "AX":
        return "AH"
    if p == "AXR":
        return "ER"
    raise ValueError(f"unknown phone label {label!r}")


def phone_to_id(label: str) -> int:
    """Id in PHONES of a phone label (normalised first); raises ValueError on an unknown label."""
    return _ID[normalize_phone(label)]


def id_to_phone(i: int) -> str:
    return PHONES[int(i)]
