"""The motion generator: shapes, the LFM gate, gradients through both streams, any length."""

from __future__ import annotations

import pytest
import torch

from pdgs.trainer.motion import FUSIONS, MotionConfig, MotionGenerator, wrong_phone_spans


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
    cfg = MotionConfig(hidden=32, audio_dropout=0.5, feature_dropout=0.2, expression_on_lips=False)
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
    assert not torch.equal(m(*x)[0], a)  # training: dropped features and audio contexts
    assert "expression_mask" not in m.state_dict()  # derived from the config: old checkpoints load
    with pytest.raises(ValueError):
        MotionConfig(audio_dropout=1.0)


def test_feature_augmentation_moves_the_voice_not_the_timing():
    from pdgs.trainer.motion import augment_features

    torch.manual_seed(3)
    b, t = 64, 5
    x = torch.zeros(b, t, 4, 81)
    x[..., 40] = 10.0  # one formant-like peak at mel bin 40, the same in every frame
    x[..., 80] = torch.arange(t, dtype=torch.float32)[None, :, None]  # energy rising over time
    flat = x.reshape(b, t, -1)
    assert torch.equal(augment_features(flat, 0.0), flat)
    y = augment_features(flat, 1.0).reshape(b, t, 4, 81)
    mel, energy = y[..., :80], y[..., 80]
    peaks = (mel - mel.median(-1, keepdim=True).values).argmax(-1)  # [B, T, 4]
    assert (peaks == peaks[:, :1, :1]).all()  # one shift per window: every frame and row alike
    assert 1 < len(peaks[:, 0, 0].unique()) and ((peaks - 40).abs() <= 3).all()
    rise = energy - energy[:, :1]  # a gain per window: the energy's course over time is kept
    torch.testing.assert_close(rise, x[..., 80] - x[:, :1, :, 80])
    with pytest.raises(ValueError):
        MotionGenerator(MotionConfig(hidden=32, feature_augment=1.0), audio_dim=20, vocab_size=41, num_vertices=40,
                        lip_vertices=torch.tensor([1, 3]), expression_basis=torch.randn(6, 40, 3))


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


def test_viseme_table_moves_the_lips_of_its_phoneme_in_any_context():
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5, 7, 9, 11])
    cfg = MotionConfig(hidden=32, viseme_table=True, phoneme_noise=0.3)
    m = MotionGenerator(cfg, audio_dim=20, vocab_size=41, num_vertices=40, lip_vertices=lips,
                        expression_basis=torch.randn(6, 40, 3)).eval()
    audio, ph, blink = _inputs(t=9, b=1)
    assert torch.equal(m(audio, ph, blink)[0], torch.zeros(1, 9, 40, 3))  # zero at the start
    with torch.no_grad():
        m.visemes.weight[7] = 1.0  # token 7: every lip coordinate +1
    for context in (ph, torch.randint(0, 41, ph.shape)):
        c = context.clone()
        c[0, 4] = 7
        d = m(audio, c, blink)[0][0]
        with_7 = (c[0] == 7)
        assert torch.equal(d[with_7][:, lips], torch.ones(int(with_7.sum()), 6, 3))
        assert (d[~with_7] == 0).all() and (d[:, [0, 2, 4]] == 0).all()
    assert m.phoneme_branch(c)[0, 4].eq(1).all()  # the phoneme branch carries the visemes too
    plain = MotionGenerator(MotionConfig(hidden=32), audio_dim=20, vocab_size=41, num_vertices=40, lip_vertices=lips,
                            expression_basis=torch.randn(6, 40, 3))
    assert not any(k.startswith("visemes") for k in plain.state_dict())  # older checkpoints load unchanged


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


def test_phoneme_noise_is_training_only():
    m = _model()
    _nonzero_heads(m)
    m.cfg = MotionConfig(hidden=32, phoneme_noise=0.5)
    x = _inputs(t=11, b=4)
    m.eval()
    assert torch.equal(m(*x)[0], m(*x)[0])
    m.train()
    torch.manual_seed(1)
    assert not torch.equal(m(*x)[0], m.eval()(*x)[0])
    with pytest.raises(ValueError):
        MotionConfig(phoneme_noise=1.0)


def test_wrong_phone_spans_known_answers():
    torch.manual_seed(0)
    ph = torch.arange(60).reshape(3, 20) % 41
    keep = torch.tensor([7, 9, 12])
    assert torch.equal(wrong_phone_spans(ph, 0.0, 41, keep), ph)  # share 0: nothing changes
    for _ in range(50):
        out = wrong_phone_spans(ph, 0.9999, 41, keep, span=(3, 5))
        for row, orig in zip(out, ph, strict=True):
            changed = (row != orig).nonzero()[:, 0]
            if len(changed) == 0:  # the one drawn token happened to equal every original under the span
                continue
            assert changed.max() - changed.min() + 1 <= 5  # one span of at most 5 frames ...
            new = row[changed].unique()
            assert len(new) == 1 and int(new) not in keep.tolist()  # ... of one token, never a kept one
    hits = sum(bool((wrong_phone_spans(ph, 0.5, 41) != ph).any(1)[0]) for _ in range(400))
    assert 150 < hits < 250  # about half of the windows
    with pytest.raises(ValueError):
        MotionConfig(phoneme_span_noise=1.0)


def test_wrong_phone_spans_are_training_only_and_reach_the_closure_blend():
    torch.manual_seed(0)
    lips = torch.tensor([1, 3, 5])
    pose = torch.tensor([[0.0, -1.0, 0.0]] * 3)
    m = MotionGenerator(MotionConfig(hidden=16, closure_blend=1.0, phoneme_span_noise=0.9999), audio_dim=20,
                        vocab_size=41, num_vertices=8, lip_vertices=lips, expression_basis=torch.randn(4, 8, 3),
                        closure_pose=pose, closure_tokens=torch.tensor([7]))
    g = torch.Generator().manual_seed(1)
    audio, blink = torch.randn(4, 16, 20, generator=g), torch.rand(4, 16, generator=g)
    ph = torch.full((4, 16), 7)  # every frame a bilabial: the blend holds every frame's lips closed
    m.eval()
    assert torch.allclose(m(audio, ph, blink)[0][:, :, lips], pose.expand(4, 16, 3, 3))  # evaluated: as given
    m.train()
    lips_now = m(audio, ph, blink)[0][:, 1:-1, lips]  # inner frames: the blend's kernel reaches no edge
    open_frames = ~torch.isclose(lips_now, pose.expand_as(lips_now)).all(-1).all(-1)  # [B, T - 2]
    assert 2 <= int(open_frames.sum(1).max()) <= 13  # a span of 3-12 wrong frames (+-1 of blend) left open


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
