"""A non-English video prepares: the phone models are English, so pdgs-prepare warns (stderr and
dataset.json) instead of failing. Detected from the English recogniser's low confidence
(pdgs.phonemes.pipeline.ENGLISH_MIN_CONFIDENCE): a hint, not a language identifier.

data/es_espeak_3s.wav: Spanish synthesised for this test with espeak-ng 1.51 (`espeak-ng -v es -s 150
"Buenos días a todos. Hoy quiero hablarles de la economía de nuestro país..."`), 16 kHz, first 3.2 s."""

from __future__ import annotations

import json
from pathlib import Path

from media import FACE_VIDEO_30FPS, SPEECH

SPANISH = Path(__file__).parent / "data" / "es_espeak_3s.wav"


def test_spanish_speech_prepares_with_a_warning(tmp_path, capsys):
    from pdgs.trainer.prepare.cli import main

    out = tmp_path / "ds"
    assert main([str(FACE_VIDEO_30FPS), "--audio", str(SPANISH), "--out", str(out), "--size", "128",
                 "--max-seconds", "3", "--quiet"]) == 0
    manifest = json.loads((out / "dataset.json").read_text())
    assert any("may not be English" in w for w in manifest["warnings"]), manifest["warnings"]
    check = manifest["info"]["phonemes"].get("language_check") or json.loads(
        (out / "phonemes" / "phonemes.json").read_text())["info"]["language_check"]
    assert check["likely_english"] is False and check["confidence"] < check["min_confidence"]
    err = [line for line in capsys.readouterr().err.splitlines() if "may not be English" in line]
    assert len(err) == 1 and err[0].startswith("pdgs-prepare: warning:"), err


def test_english_speech_is_not_flagged():
    from pdgs.features import load_audio
    from pdgs.phonemes import phonemes_for_audio

    _, info = phonemes_for_audio(load_audio(SPEECH / "mother.flac", sr=16000))  # confidence 0.885
    assert info["language_check"]["likely_english"] is True
    assert not any("may not be English" in w for w in info["warnings"])
