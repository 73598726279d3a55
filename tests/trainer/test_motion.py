"""The motion generator: shapes, the LFM gate, gradients through both streams, any length."""

from __future__ import annotations

import pytest
import torch

from pdgs.trainer.motion import FUSIONS, MotionConfig, MotionGenerator


def _model(fusion="gated", v=40, k=6):
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5, 7, 9, 11])
    return MotionGenerator(MotionConfig(hidden=32, fusion=fusion), audio_dim=20, vocab_size=41,
                           num_vertices=v, lip_vertices=lips, expression_basis=torch.randn(k, v, 3))


def _inputs(t=13, b=2):
    g = torch.Generator().manual_seed(1)
    return torch.randn(b, t, 20, generator=g), torch.randint(0, 41, (b, t), generator=g), torch.rand(b, t)


def _nonzero_heads(m):
    # Zero-initialised heads would stop gradients at the first step; perturb them for the test.
    with torch.no_grad():
        for p in (m.exp_head.weight, m.lip_decoder[-1].weight):
            p.normal_(0, 0.1)


@pytest.mark.parametrize("fusion", FUSIONS)
def test_shapes_any_length_and_gate(fusion):
    m = _model(fusion)
    for t in (1, 7, 50):
        deform, gate = m(*_inputs(t))
        assert deform.shape == (2, t, 40, 3) and gate.shape == (2, t)
    s = m.streams(*_inputs())
    assert s["g"].shape == s["h"].shape == (2, 13, 32) and s["e"].shape == (2, 13, 64)
    if fusion == "gated":
        assert (s["g"] >= 0).all() and (s["g"] <= 1).all() and s["g"].std() > 0
    else:
        assert (s["g"] == 0).all()


def test_starts_without_motion_and_lip_motion_stays_on_lip_vertices():
    m = _model()
    deform, _ = m(*_inputs())
    assert (deform == 0).all()
    with torch.no_grad():
        m.lip_decoder[-1].bias.normal_()
    deform, _ = m(*_inputs())
    moved = deform.abs().sum((0, 1, 3)) > 0
    assert moved.nonzero().squeeze(1).tolist() == [1, 3, 5, 7, 9, 11]


@pytest.mark.parametrize("fusion", FUSIONS)
def test_gradients_reach_every_parameter(fusion):
    m = _model(fusion)
    _nonzero_heads(m)
    deform, gate = m(*_inputs())
    (deform.square().sum() + gate.sum()).backward()
    missing = [n for n, p in m.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    if fusion == "none":  # audio only: the phoneme branch is not part of the model's output
        missing = [n for n in missing if not n.startswith(("phoneme_embedding", "phoneme_context"))]
    assert not missing, missing


def test_gate_changes_with_phonemes():
    m = _model("gated")
    audio, ph, blink = _inputs()
    g1 = m.streams(audio, ph, blink)["g"]
    g2 = m.streams(audio, (ph + 5) % 41, blink)["g"]
    assert (g1 - g2).abs().max() > 1e-4


def test_receptive_field_is_what_the_output_depends_on():
    """The receptive field the export writes into the bundle (the player's block context) is read
    off the layers; measured: the centre frame's output moves when an input frame rf // 2 away
    changes, and not when one frame further does."""
    m = _model("gated").eval()
    _nonzero_heads(m)
    rf = m.receptive_field
    assert rf == 31 and m.audio_encoder.receptive_field == 17 and m.phoneme_context.receptive_field == 7
    t, c, half = 81, 40, rf // 2
    audio, phonemes, blink = _inputs(t, b=1)
    with torch.no_grad():
        ref, _ = m(audio, phonemes, blink)
        for offset, moves in ((half, True), (half + 1, False), (-half, True), (-(half + 1), False)):
            changed = audio.clone()
            changed[0, c + offset] += 5.0
            out, _ = m(changed, phonemes, blink)
            assert bool((out[0, c] - ref[0, c]).abs().max() > 1e-6) == moves, offset


def test_generalisation_options_train_only_and_lips_left_to_the_articulation_stream():
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5, 7, 9, 11])
    cfg = MotionConfig(hidden=32, audio_dropout=0.5, expression_on_lips=False)
    m = MotionGenerator(cfg, audio_dim=20, vocab_size=41, num_vertices=40, lip_vertices=lips,
                        expression_basis=torch.randn(6, 40, 3))
    _nonzero_heads(m)
    x = _inputs(t=9, b=8)
    s = m.streams(*x)
    assert (s["d_exp"][:, :, lips] == 0).all() and s["d_exp"][:, :, 0].abs().sum() > 0
    m.eval()  # as exported: no dropout, the same output every time
    a, b = m(*x)[0], m(*x)[0]
    assert torch.equal(a, b)
    m.train()
    assert not torch.equal(m(*x)[0], a)  # training: dropped audio contexts
    assert "expression_mask" not in m.state_dict()  # derived from the config: old checkpoints load
    with pytest.raises(ValueError):
        MotionConfig(audio_dropout=1.0)


def test_voice_offsets_move_each_windows_mean_smoothly_over_the_mel_axis():
    from pdgs.trainer.motion import VOICE_OFFSET_RMS, voice_offsets

    torch.manual_seed(4)
    b, t = 2000, 6
    x = torch.randn(b, t, 4 * 81)
    y = voice_offsets(x, 1.0)
    d = (y - x).reshape(b, t, 4, 81)
    assert torch.allclose(d, d[:, :1, :1].expand_as(d), atol=1e-5)  # one offset per window: every frame and row
    mel = d[:, 0, 0, :80]
    assert float(mel.pow(2).mean().sqrt()) == pytest.approx(VOICE_OFFSET_RMS, rel=0.05)
    assert float(d[:, 0, 0, 80].std()) == pytest.approx(1.0, rel=0.1)  # the log-energy gain
    assert float(mel.diff(dim=-1).abs().mean()) < 0.2 * float(mel.abs().mean())  # a smooth curve, not noise
    assert torch.equal(voice_offsets(x, 0.0), x)


def test_expression_augment_reaches_the_expression_stream_alone_and_only_in_training():
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5, 7, 9, 11])
    m = MotionGenerator(MotionConfig(hidden=32, expression_augment=1.0), audio_dim=2 * 81, vocab_size=41,
                        num_vertices=40, lip_vertices=lips, expression_basis=torch.randn(6, 40, 3))
    _nonzero_heads(m)
    g = torch.Generator().manual_seed(1)
    x = (torch.randn(3, 9, 2 * 81, generator=g), torch.randint(0, 41, (3, 9), generator=g), torch.rand(3, 9))
    plain = m.eval().streams(*x)
    heard = m.train().streams(*x)
    assert torch.equal(heard["d_lip"], plain["d_lip"]) and torch.equal(heard["h"], plain["h"])
    assert not torch.allclose(heard["d_exp"], plain["d_exp"])
    assert torch.equal(m.eval().streams(*x)["d_exp"], plain["d_exp"])
    with pytest.raises(ValueError, match="expression_augment"):
        MotionGenerator(MotionConfig(hidden=32, expression_augment=1.0), audio_dim=20, vocab_size=41, num_vertices=40,
                        lip_vertices=lips, expression_basis=torch.randn(6, 40, 3))
    with pytest.raises(ValueError):
        MotionConfig(expression_augment=-1.0)


def test_expression_radius_keeps_the_weights_within_the_speakers_range():
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5, 7, 9, 11])
    tracked = torch.randn(200, 6) * torch.tensor([1.0, 2.0, 0.5, 1.0, 1.0, 3.0])  # [T, K] basis weights
    m = MotionGenerator(MotionConfig(hidden=32, expression_radius=1.0), audio_dim=20, vocab_size=41, num_vertices=40,
                        lip_vertices=lips, expression_basis=torch.randn(6, 40, 3), expression_range=tracked)
    cap = float((tracked / tracked.std(0)).norm(dim=1).max())
    assert float(m.expression_cap) == pytest.approx(cap, rel=1e-5)
    _nonzero_heads(m)
    m.eval()
    with torch.no_grad():
        m.exp_head.weight.mul_(1e3)  # far beyond anything tracked
        w = m.streams(*_inputs())["exp_weights"]
        r = (w / m.expression_scale).norm(dim=-1)
        assert float(r.max()) == pytest.approx(cap, rel=1e-4)  # capped, the direction kept
        m.exp_head.weight.mul_(1e-6)
        free = MotionGenerator(MotionConfig(hidden=32), audio_dim=20, vocab_size=41, num_vertices=40,
                               lip_vertices=lips, expression_basis=m.expression_basis).eval()
        free.load_state_dict({k: v for k, v in m.state_dict().items() if not k.startswith("expression_")}, strict=False)
        x = _inputs()
        torch.testing.assert_close(m.streams(*x)["exp_weights"], free.streams(*x)["exp_weights"])  # inside: unchanged
    assert "expression_cap" in m.state_dict() and "expression_cap" not in _model().state_dict()
    with pytest.raises(ValueError, match="tracked basis weights"):
        MotionGenerator(MotionConfig(hidden=32, expression_radius=0.99), audio_dim=20, vocab_size=41, num_vertices=40,
                        lip_vertices=lips, expression_basis=torch.randn(6, 40, 3))
    with pytest.raises(ValueError):
        MotionConfig(expression_radius=1.5)


@pytest.mark.parametrize("fusion", FUSIONS)
def test_audio_branch_is_the_decoder_on_the_audio_context_alone(fusion):
    """audio_branch: the lips the LFM gives at g = 0 (the decoder on h), [B, T, L, 3]; the phonemes
    do not reach it; None without a gate."""
    m = _model(fusion)
    _nonzero_heads(m)
    audio, ph, blink = _inputs()
    got = m.audio_branch(audio)
    if fusion != "gated":
        assert got is None
        return
    h = m.streams(audio, ph, blink)["h"]
    torch.testing.assert_close(got, m.lip_decoder(h).reshape(2, 13, 6, 3))
    m.eval()
    torch.testing.assert_close(m.audio_branch(audio), got)
    m.zero_grad()
    m.audio_branch(audio).square().sum().backward()  # it trains the audio encoder and the decoder alone
    assert m.audio_encoder.inp.weight.grad.abs().sum() > 0 and m.lip_decoder[-1].weight.grad.abs().sum() > 0
    assert m.phoneme_embedding.weight.grad is None and m.fusion.gate[0].weight.grad is None


@pytest.mark.parametrize("lookahead", [1, 4, 8])
def test_lookahead_bounds_the_future_frames_an_output_depends_on(lookahead):
    """A live model (`pdgs-train --lookahead L`): the centre frame's output moves when an input L
    frames ahead changes (audio or phoneme) and not when one L + 1 ahead does; the past keeps its
    reach (history); same parameters as the symmetric model."""
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5, 7, 9, 11])
    m = MotionGenerator(MotionConfig(hidden=32, lookahead=lookahead), audio_dim=20, vocab_size=41,
                        num_vertices=40, lip_vertices=lips, expression_basis=torch.randn(6, 40, 3)).eval()
    _nonzero_heads(m)
    assert m.lookahead == lookahead and m.history == m.receptive_field - 1 - min(lookahead, 15) == 30 - lookahead
    assert set(m.state_dict()) == set(_model().state_dict())
    t, c = 81, 40
    audio, phonemes, blink = _inputs(t, b=1)
    with torch.no_grad():
        ref, _ = m(audio, phonemes, blink)
        for offset, moves in ((lookahead, True), (lookahead + 1, False), (lookahead + 5, False),
                              (-m.history, True), (-(m.history + 1), False)):
            changed = audio.clone()
            changed[0, c + offset] += 5.0
            out, _ = m(changed, phonemes, blink)
            assert bool((out[0, c] - ref[0, c]).abs().max() > 1e-6) == moves, ("audio", offset)
        ph = phonemes.clone()
        ph[0, c + lookahead + 1] = (ph[0, c + lookahead + 1] + 7) % 41
        out, _ = m(audio, ph, blink)
        assert (out[0, c] - ref[0, c]).abs().max() == 0


@pytest.mark.parametrize("phoneme_lookahead", [1, 2])
def test_phoneme_lookahead_bounds_the_future_tokens_alone(phoneme_lookahead):
    """`--lookahead 4 --phoneme-lookahead P`: a token P frames ahead moves the centre frame's
    output, one P + 1 ahead does not, while the audio still reaches 4 ahead."""
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5, 7, 9, 11])
    m = MotionGenerator(MotionConfig(hidden=32, lookahead=4, phoneme_lookahead=phoneme_lookahead), audio_dim=20,
                        vocab_size=41, num_vertices=40, lip_vertices=lips,
                        expression_basis=torch.randn(6, 40, 3)).eval()
    _nonzero_heads(m)
    assert m.lookahead == 4 and m.phoneme_lookahead == phoneme_lookahead
    t, c = 81, 40
    audio, phonemes, blink = _inputs(t, b=1)
    with torch.no_grad():
        ref, _ = m(audio, phonemes, blink)
        for offset, moves in ((phoneme_lookahead, True), (phoneme_lookahead + 1, False), (4, False)):
            ph = phonemes.clone()
            ph[0, c + offset] = (ph[0, c + offset] + 7) % 41
            out, _ = m(audio, ph, blink)
            assert bool((out[0, c] - ref[0, c]).abs().max() > 1e-6) == moves, ("phonemes", offset)
        changed = audio.clone()
        changed[0, c + 4] += 5.0
        assert (m(changed, phonemes, blink)[0][0, c] - ref[0, c]).abs().max() > 1e-6
    with pytest.raises(ValueError, match="phoneme_lookahead"):
        MotionConfig(lookahead=2, phoneme_lookahead=3)


def test_symmetric_model_reports_half_its_window_each_side_and_refuses_zero_lookahead():
    m = _model()
    assert m.lookahead == m.history == m.receptive_field // 2 == 15
    with pytest.raises(ValueError, match="lookahead"):
        MotionConfig(lookahead=0)
