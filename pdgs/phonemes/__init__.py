"""Phonemes for speech (torch-free, shared by the trainer and the player): the vocabulary, Praat
TextGrid files, pocketsphinx alignment and recognition, and the frame-centre token rule."""

from pdgs.phonemes.intervals import clean_intervals, tokens_for_frames
from pdgs.phonemes.pipeline import phonemes_for_audio
from pdgs.phonemes.textgrid import Tier, read_textgrid, write_textgrid
from pdgs.phonemes.vocab import (
    BILABIALS,
    OPEN_VOWELS,
    PHONES,
    SIL,
    SP,
    VOCAB_SIZE,
    VOCAB_VERSION,
    id_to_phone,
    phone_to_id,
)

__all__ = [
    "BILABIALS", "OPEN_VOWELS", "PHONES", "SIL", "SP", "VOCAB_SIZE", "VOCAB_VERSION", "Tier",
    "clean_intervals", "id_to_phone", "phone_to_id", "phonemes_for_audio", "read_textgrid",
    "tokens_for_frames", "write_textgrid",
]
