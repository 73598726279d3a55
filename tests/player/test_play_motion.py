"""The player's motion stage: onnxruntime in blocks with context equals one run over the whole
speech, and the speech stage's checks (frame count, silence as idle speech, empty audio)."""

from __future__ import annotations

import numpy as np
import pytest

from pdgs.errors import PdgsError
from pdgs.features import write_wav16
from pdgs.player.bundle import load_bundle
from pdgs.player.motion import MotionModel
from pdgs.player.speech import load_speech_audio, prepare_speech

from media import SPEECH


def test_blocks_with_context_equal_one_run(tiny_bundle):
    b = load_bundle(tiny_bundle[1])
    speech = prepare_speech(SPEECH / "peter.flac", transcript=SPEECH / "peter.txt")
    t = speech.num_frames
    assert t == -(-speech.audio.size // 640)
    model = MotionModel.of(b)
    blink = np.linspace(0, 1, t, dtype=np.float32)
    whole, gate_whole = model.run(speech.features, speech.tokens, blink, block=10_000)
    blocks, gate_blocks = model.run(speech.features, speech.tokens, blink, block=7)
    assert whole.shape == (t, b.num_vertices, 3) and gate_whole.shape == (t,)
    assert np.abs(whole).max() > 1e-4  # the nudged model moves the mesh
    np.testing.assert_allclose(blocks, whole, atol=1e-5)
    np.testing.assert_allclose(gate_blocks, gate_whole, atol=1e-5)


def test_silent_audio_is_idle_speech_and_empty_audio_is_refused(tmp_path):
    write_wav16(tmp_path / "silent.wav", np.zeros(16000, np.float32))
    assert load_speech_audio(tmp_path / "silent.wav").size == 16000
    speech = prepare_speech(tmp_path / "silent.wav", transcript=None)
    assert speech.idle and speech.num_frames == 25 and not speech.tokens.any()
    assert speech.phoneme_info["source"] == "silence" and "silent" in speech.phoneme_info["warnings"][0]
    (tmp_path / "empty.wav").write_bytes(b"")
    with pytest.raises(PdgsError, match="empty"):
        load_speech_audio(tmp_path / "empty.wav")
    (tmp_path / "noise.wav").write_bytes(b"RIFF\x00\x00not audio at all" * 10)
    with pytest.raises(PdgsError):
        load_speech_audio(tmp_path / "noise.wav")


def test_the_face_rests_in_pauses_of_the_speech(tiny_bundle):
    """MotionModel.run(audio=...) rests in the speech's pauses (pdgs.pauses, as pdgs-play does): a
    short pause holds the bundle's pause face on the masked vertices, the unmasked ones keep the
    model's motion; a 2 s pause closes to the neutral; with a silence face, a pause of a second holds it."""
    import dataclasses

    from pdgs.pauses import LONG_PAUSE_FRAMES

    tone = (0.1 * np.sin(np.arange(16000) * 0.2)).astype(np.float32)
    audio = np.concatenate([tone, np.zeros(16000, np.float32), tone[:8000], np.zeros(32000, np.float32), tone])
    t = -(-audio.size // 640)  # speech 0-24, a 1 s pause 25-49, speech 50-62, a 2 s pause 62/63-112, speech
    assert 50 > LONG_PAUSE_FRAMES > 25
    b = load_bundle(tiny_bundle[1])
    v = b.num_vertices
    model = MotionModel.of(dataclasses.replace(b, rest_face=np.zeros((v, 3), np.float32),
                                               rest_mask=np.ones(v, np.float32)))  # as a bundle of before
    from pdgs.features import compute_features

    feats = compute_features(audio)
    from pdgs.phonemes import SIL, phone_to_id

    tokens = np.full(t, 5, np.int64)
    tokens[25:50] = tokens[63:113] = phone_to_id(SIL)  # the aligner's silences
    blink = np.zeros(t, np.float32)
    raw, _ = model.run(feats, tokens, blink)
    rested, _ = model.run(feats, tokens, blink, audio=audio)  # no pause face: every vertex rests closed
    assert np.abs(raw[30:45]).max() > 0 and np.abs(rested[30:45]).max() == 0
    np.testing.assert_array_equal(rested[:20], raw[:20])
    tokens[46:50] = phone_to_id("B")  # a /b/ closure is quiet too: the pause ends with it, it is not rested
    ended, _ = model.run(feats, tokens, blink, audio=audio)
    np.testing.assert_array_equal(ended[46:50], model.run(feats, tokens, blink)[0][46:50])
    np.testing.assert_array_equal(ended[30:40], rested[30:40])
    tokens[46:50] = phone_to_id(SIL)
    face = np.full((v, 3), 1e-3, np.float32)
    mask = (np.arange(v) % 2).astype(np.float32)  # odd vertices rest, even ones move on
    model = MotionModel.of(dataclasses.replace(b, rest_face=face, rest_mask=mask))
    rested, _ = model.run(feats, tokens, blink, audio=audio)
    np.testing.assert_allclose(rested[30:45, 1::2], 1e-3, rtol=0, atol=1e-7)  # the pause face in the short pause
    np.testing.assert_array_equal(rested[30:45, 0::2], raw[30:45, 0::2])  # unmasked: the model's motion
    assert np.abs(rested[70:105, 1::2]).max() == 0  # the long pause: the closed neutral
    np.testing.assert_array_equal(rested[:20], raw[:20])
    quiet = np.full((v, 3), -2e-3, np.float32)
    model = MotionModel.of(dataclasses.replace(b, rest_face=face, rest_mask=mask, silence_face=quiet))
    silent, _ = model.run(feats, tokens, blink, audio=audio)
    np.testing.assert_allclose(silent[30:45, 1::2], -2e-3, rtol=0, atol=1e-7)  # a second's pause: the silence face
    np.testing.assert_array_equal(silent[30:45, 0::2], raw[30:45, 0::2])
    assert np.abs(silent[70:105, 1::2]).max() == 0  # the long pause: the closed neutral still
    np.testing.assert_array_equal(silent[:20], raw[:20])


def test_the_motion_gain_scales_the_model_and_not_the_blink(tiny_bundle):
    """MotionModel.run: the model's deformation D as motion_mean + motion_gain x (D - motion_mean) per
    vertex, then the blink shape added whole (the eyelids close as far as the tracked blink says)."""
    import dataclasses

    b = load_bundle(tiny_bundle[1])
    v = b.num_vertices
    speech = prepare_speech(SPEECH / "peter.flac", transcript=SPEECH / "peter.txt")
    t = speech.num_frames
    blink = np.linspace(0, 1, t, dtype=np.float32)
    shape = np.random.default_rng(1).normal(0, 1e-3, (v, 3)).astype(np.float32)
    gain = np.linspace(0, 1, v, dtype=np.float32)
    centre = np.random.default_rng(2).normal(0, 1e-3, (v, 3)).astype(np.float32)
    plain = dataclasses.replace(b, blink_shape=np.zeros((v, 3), np.float32), blink_mean=0.0,
                                motion_gain=np.ones(v, np.float32), motion_mean=centre)
    model, _ = MotionModel.of(plain).run(speech.features, speech.tokens, blink)
    assert np.abs(model).max() > 1e-4  # gain 1: the model's motion whole, whatever the mean
    gained, _ = MotionModel.of(dataclasses.replace(plain, blink_shape=shape, blink_mean=0.25,
                                                   motion_gain=gain)).run(speech.features, speech.tokens, blink)
    want = centre + gain[None, :, None] * (model - centre) + (blink - 0.25)[:, None, None] * shape[None]
    np.testing.assert_allclose(gained, want, rtol=0, atol=1e-6)
    np.testing.assert_allclose(gained[:, 0], centre[0] + (blink - 0.25)[:, None] * shape[0], rtol=0, atol=1e-6)
    assert np.abs(model[:, 0] - centre[0]).max() > 1e-4  # gain 0: the mean and the blink, not the model
