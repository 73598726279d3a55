"""The dual-stream motion generator of PD-GS: audio (and phonemes) -> per-vertex deformation of
the proxy mesh, D_total = D_lip + D_exp.

Shapes (B batch, T frames, F audio feature size per frame, V mesh vertices, L lip/jaw vertices,
K expression basis size, H hidden size):
  audio    [B, T, F] float   features per video frame (pdgs.features)
  phonemes [B, T]    int64   one token per frame (pdgs.phonemes vocabulary)
  blink    [B, T]    float   eye-blink signal of the frame
  -> deform [B, T, V, 3] float (head coordinates, metres), gate [B, T] (mean gate per frame)

Temporal context comes from dilated 1-D convolutions with "same" padding, so any sequence length
works and the ONNX export has a free T axis (`receptive_field` computes each from the layers; with
cfg.lookahead L the windows shift into the past so no output sees more than L future frames, the
live player's bound, `lookahead` / `history`; cfg.phoneme_lookahead bounds the phoneme stream
alone, `phoneme_lookahead`):
  expression:      kernel 3, dilations 1, 2, 4, 8 -> receptive field 31 frames (+-15, the model's)
  audio context:   kernel 3, dilations 1, 2, 4, 1 -> receptive field 17 frames (+-8, +-320 ms)
  phoneme context: kernel 3, dilations 1, 2       -> receptive field  7 frames (+-3, +-120 ms)
  closure blend:   kernel 3 over the /p b m/ tokens -> 3 frames (+-1), inside the above

The closure blend (cfg.closure_blend, docs/training.md "Keeping closures") pulls the lip/jaw vertices
onto the speaker's closed lips on /p b m/ frames; the training-only options (audio dropout, the
expression stream's other voices) leave the exported graph as it is.
"""

from __future__ import annotations

import torch
from torch import nn

from pdgs.trainer.config import FUSIONS, MotionConfig  # noqa: F401  (the settings live with the others)


class TemporalEncoder(nn.Module):
    """[B, T, C_in] -> [B, T, C_out] by residual dilated convolutions over time.

    lookahead None: every convolution is centred ("same" padding, edges replicated). lookahead L:
    the taps are shifted into the past so that the whole stack sees at most L future frames (the
    first layers keep what they can of their symmetric window, the later ones become causal); the
    parameters are the same, only the padding moves (`pads`: the (past, future) padding per layer)."""

    def __init__(self, c_in: int, c_out: int, dilations: tuple[int, ...], lookahead: int | None = None):
        super().__init__()
        self.inp = nn.Linear(c_in, c_out)
        self.convs = nn.ModuleList(nn.Conv1d(c_out, c_out, 3, dilation=d) for d in dilations)
        budget = sum(dilations) if lookahead is None else int(lookahead)
        if budget < 0:
            raise ValueError("lookahead must be >= 0 frames")
        self.pads = []
        for d in dilations:
            future = min(d, budget)
            budget -= future
            self.pads.append((2 * d - future, future))
        self.act = nn.GELU()

    @property
    def receptive_field(self) -> int:
        """Frames of input one output frame depends on: 1 + sum over the convolutions of (k - 1) * d."""
        return 1 + sum((c.kernel_size[0] - 1) * c.dilation[0] for c in self.convs)

    @property
    def lookahead(self) -> int:
        """Future frames one output frame depends on."""
        return sum(future for _, future in self.pads)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.act(self.inp(x)).transpose(1, 2)  # [B, C, T]
        for conv, pad in zip(self.convs, self.pads, strict=True):
            y = y + self.act(conv(nn.functional.pad(y, pad, mode="replicate")))
        return y.transpose(1, 2)


FEATURE_CHANNELS = 81  # pdgs.features: 80 log-mel + log-energy per row


VOICE_OFFSET_TERMS = 8  # cosines over the mel axis: 77-95 % of a new voice's mean offset (docs/training.md)
VOICE_OFFSET_RMS = 2.0  # their rms over the channels at strength 1, natural-log power (new voices: 1.7-3.2)


def voice_offsets(audio: torch.Tensor, strength: float, rows: int = 4, channels: int = FEATURE_CHANNELS
                  ) -> torch.Tensor:
    """Another voice and microphone for each training window, as they move the features' mean: raw
    features audio [B, T, rows * channels] plus, per window, a smooth random curve over the mel
    channels (VOICE_OFFSET_TERMS cosines, N(0, s) amplitudes, VOICE_OFFSET_RMS x strength rms over the
    channels) and a N(0, strength) gain on the log energy, the same on every row and frame."""
    b, t, _ = audio.shape
    n, dev, dt = channels - 1, audio.device, audio.dtype
    k = torch.arange(VOICE_OFFSET_TERMS, device=dev, dtype=dt)
    cos = torch.cos(torch.pi * k[:, None] * (torch.arange(n, device=dev, dtype=dt)[None] + 0.5) / n)  # [K, n]
    sigma = VOICE_OFFSET_RMS * strength / ((VOICE_OFFSET_TERMS + 1) / 2) ** 0.5  # k = 0 counts twice
    mel = (torch.randn(b, VOICE_OFFSET_TERMS, device=dev, dtype=dt) * sigma) @ cos  # [B, n]
    energy = torch.randn(b, 1, device=dev, dtype=dt) * strength
    row = torch.cat([mel, energy], -1)  # [B, channels]
    return audio + row.repeat(1, rows)[:, None, :]


def _mlp(c_in: int, c_hidden: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_hidden), nn.GELU(), nn.Linear(c_hidden, c_out))


class LinguisticFusion(nn.Module):
    """The LFM: g = sigmoid(MLP_gate([h, e])), f = (1 - g) * h + g * MLP_ph(e).
    The `concat` variant replaces it by MLP([h, e]); `none` passes h through."""

    def __init__(self, hidden: int, phoneme_dim: int, fusion: str):
        super().__init__()
        self.fusion = fusion
        if fusion == "gated":
            self.gate = _mlp(hidden + phoneme_dim, hidden, hidden)
            self.phoneme = _mlp(phoneme_dim, hidden, hidden)
        elif fusion == "concat":
            self.mix = _mlp(hidden + phoneme_dim, hidden, hidden)

    def forward(self, h: torch.Tensor, e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """h [B, T, H], e [B, T, P] -> f [B, T, H], g [B, T, H] (zeros without a gate)."""
        if self.fusion == "gated":
            g = torch.sigmoid(self.gate(torch.cat([h, e], -1)))
            return (1 - g) * h + g * self.phoneme(e), g
        if self.fusion == "concat":
            return self.mix(torch.cat([h, e], -1)), torch.zeros_like(h)
        return h, torch.zeros_like(h)


class MotionGenerator(nn.Module):
    """Expression stream (audio + blink -> basis weights -> D_exp) and articulation stream
    (audio context h_t, phoneme embedding e_t, LFM, decoder -> D_lip on the lip/jaw vertices)."""

    def __init__(self, cfg: MotionConfig, audio_dim: int, vocab_size: int, num_vertices: int,
                 lip_vertices: torch.Tensor, expression_basis: torch.Tensor,
                 feature_mean: torch.Tensor | None = None, feature_std: torch.Tensor | None = None,
                 closure_pose: torch.Tensor | None = None, closure_tokens: torch.Tensor | None = None,
                 expression_range: torch.Tensor | None = None):
        """closure_pose [L, 3]: the speaker's closed lips (tracked motion of the lip/jaw vertices on
        closed /p b m/ frames, `closure_pose_of`), closure_tokens [n]: the /p b m/ token ids; both
        needed when cfg.closure_blend > 0. expression_range [T, K]: the tracked basis weights of the
        training frames, needed when cfg.expression_radius > 0."""
        super().__init__()
        self.cfg = cfg
        k = expression_basis.shape[0]
        assert expression_basis.shape == (k, num_vertices, 3), expression_basis.shape
        self.num_vertices = num_vertices
        self.register_buffer("lip_vertices", lip_vertices.long().clone())  # [L]
        self.register_buffer("expression_basis", expression_basis.float().clone())  # [K, V, 3]
        # Training-set feature statistics: part of the model, so the ONNX export normalises too.
        mean = torch.zeros(audio_dim) if feature_mean is None else feature_mean.float()
        std = torch.ones(audio_dim) if feature_std is None else feature_std.float()
        self.register_buffer("feature_mean", mean.clone())  # [F]
        self.register_buffer("feature_std", std.clone())  # [F]
        # Expression stream.
        self.exp_encoder = TemporalEncoder(audio_dim + 1, cfg.expression_hidden, (1, 2, 4, 8), cfg.lookahead)
        self.exp_head = nn.Linear(cfg.expression_hidden, k)
        # Articulation stream.
        self.audio_encoder = TemporalEncoder(audio_dim, cfg.hidden, (1, 2, 4, 1), cfg.lookahead)
        self.phoneme_embedding = nn.Embedding(vocab_size, cfg.phoneme_dim)
        ph_ahead = cfg.lookahead if cfg.phoneme_lookahead is None else cfg.phoneme_lookahead
        self.phoneme_context = TemporalEncoder(cfg.phoneme_dim, cfg.phoneme_dim, (1, 2), ph_ahead)
        self.fusion = LinguisticFusion(cfg.hidden, cfg.phoneme_dim, cfg.fusion)
        self.lip_decoder = _mlp(cfg.hidden, cfg.hidden, lip_vertices.numel() * 3)
        # Start from the canonical avatar: no motion until the losses ask for it.
        for head in (self.exp_head, self.lip_decoder[-1]):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)
        keep = torch.ones(num_vertices, 1)  # [V, 1] where D_exp applies
        if not cfg.expression_on_lips:
            keep[self.lip_vertices] = 0.0
        self.register_buffer("expression_mask", keep, persistent=False)  # from the config, not saved
        if cfg.closure_blend > 0:
            if closure_pose is None or closure_tokens is None:
                raise ValueError("motion.closure_blend needs the closure pose and the /p b m/ tokens")
            assert closure_pose.shape == (lip_vertices.numel(), 3), closure_pose.shape
            self.register_buffer("closure_pose", closure_pose.float().clone())  # [L, 3]
            self.register_buffer("closure_tokens", closure_tokens.long().clone())  # [n]
        if cfg.expression_radius > 0:
            if expression_range is None:
                raise ValueError("motion.expression_radius needs the training frames' tracked basis weights")
            w = expression_range.double()
            scale = w.std(0).clamp(min=1e-12)  # [K]
            radius = torch.quantile((w / scale).norm(dim=1), cfg.expression_radius)
            self.register_buffer("expression_scale", scale.float())  # [K]
            self.register_buffer("expression_cap", radius.float())  # []
        if cfg.expression_augment > 0 and audio_dim % FEATURE_CHANNELS:
            raise ValueError(f"expression_augment needs rows of {FEATURE_CHANNELS} channels, "
                             f"got {audio_dim} features")

    @property
    def receptive_field(self) -> int:
        """Frames of input one output frame depends on (centre +- receptive_field // 2): the widest
        stream, since the fusion, heads and decoder work frame by frame. Read by the export."""
        return max(enc.receptive_field for enc in self._encoders())

    def _encoders(self):
        return self.exp_encoder, self.audio_encoder, self.phoneme_context

    @property
    def lookahead(self) -> int:
        """Future frames one output frame depends on (the closure blend's one frame included); with
        symmetric windows receptive_field // 2. Read by the export, sizes the live player's buffer."""
        return max(1 if self.cfg.closure_blend > 0 else 0, *(enc.lookahead for enc in self._encoders()))

    @property
    def phoneme_lookahead(self) -> int:
        """Future frames of phoneme tokens one output frame depends on (the closure blend's one
        frame included): at most `lookahead`; the live player waits for the tokens only this far."""
        return max(1 if self.cfg.closure_blend > 0 else 0, self.phoneme_context.lookahead)

    @property
    def history(self) -> int:
        """Past frames one output frame depends on."""
        return max(enc.receptive_field - 1 - enc.lookahead for enc in self._encoders())

    def streams(self, audio, phonemes, blink):
        """-> dict of every intermediate: h [B,T,H], e [B,T,P], g [B,T,H], f [B,T,H],
        exp_weights [B,T,K], d_lip [B,T,L,3], d_exp [B,T,V,3]."""
        b, t, _ = audio.shape
        heard = None  # what the expression stream hears, when not the same features
        if self.training and self.cfg.expression_augment > 0:
            heard = voice_offsets(audio, self.cfg.expression_augment, audio.shape[-1] // FEATURE_CHANNELS)
            heard = (heard - self.feature_mean) / self.feature_std
        audio = (audio - self.feature_mean) / self.feature_std
        exp_in = torch.cat([audio if heard is None else heard, blink[..., None].to(audio.dtype)], -1)
        exp_weights = self.exp_head(self.exp_encoder(exp_in))
        if self.cfg.expression_radius > 0:  # no further from rest than the speaker went
            r = (exp_weights / self.expression_scale).norm(dim=-1, keepdim=True)  # [B, T, 1]
            exp_weights = exp_weights * (self.expression_cap / r.clamp(min=self.expression_cap))
        d_exp = torch.einsum("btk,kvc->btvc", exp_weights, self.expression_basis) * self.expression_mask
        h = self.audio_encoder(audio)
        if self.training and self.cfg.audio_dropout > 0:  # modality dropout: whole windows without audio
            h = h * (torch.rand(b, 1, 1, device=h.device) >= self.cfg.audio_dropout).to(h.dtype)
        e = self.phoneme_context(self.phoneme_embedding(phonemes))
        f, g = self.fusion(h, e)
        d_lip = self.lip_decoder(f).reshape(b, t, -1, 3)
        return {"h": h, "e": e, "g": g, "f": f, "exp_weights": exp_weights, "d_lip": d_lip, "d_exp": d_exp}

    def phoneme_branch(self, phonemes: torch.Tensor) -> torch.Tensor | None:
        """D_lip [B, T, L, 3] of the phoneme branch alone, the decoder on MLP_ph(e_t) (what the LFM
        gives at g_t = 1): trained towards the tracked lips so that the phonemes carry the closures the
        audio blurs (`loss.phoneme_branch_weight`). None unless the fusion is gated."""
        if self.cfg.fusion != "gated":
            return None
        b, t = phonemes.shape
        e = self.phoneme_context(self.phoneme_embedding(phonemes))
        return self.lip_decoder(self.fusion.phoneme(e)).reshape(b, t, -1, 3)

    def audio_branch(self, audio: torch.Tensor) -> torch.Tensor | None:
        """D_lip [B, T, L, 3] of the audio branch alone, the decoder on h_t (what the LFM gives at
        g_t = 0): trained towards the tracked lips (`loss.audio_branch_weight`) so that both of the
        gate's inputs are lips the decoder can show, and the gate chooses between two (without it
        only the phoneme branch is, and the gate stays near 1). None unless the fusion is gated."""
        if self.cfg.fusion != "gated":
            return None
        b, t, _ = audio.shape
        h = self.audio_encoder((audio - self.feature_mean) / self.feature_std)
        return self.lip_decoder(h).reshape(b, t, -1, 3)

    def closure_weights(self, phonemes: torch.Tensor) -> torch.Tensor:
        """[B, T] in [0, 1]: 1 on /p b m/ frames, 1/2 on the frames beside them (a closure that
        lands between two frame centres still shows), 0 elsewhere."""
        on = (phonemes[..., None] == self.closure_tokens).to(torch.float32).sum(-1)  # [B, T]
        kernel = torch.tensor([[[0.5, 1.0, 0.5]]], dtype=on.dtype, device=on.device)
        return torch.nn.functional.conv1d(on[:, None], kernel, padding=1)[:, 0].clamp(max=1.0)

    def forward(self, audio: torch.Tensor, phonemes: torch.Tensor, blink: torch.Tensor):
        """-> deform [B, T, V, 3] = D_lip (scattered to the lip vertices) + D_exp, gate [B, T].
        With closure_blend a: on the lip/jaw vertices (1 - a w_t) D_total + a w_t closure_pose, w_t
        the closure weights of the frame's phonemes."""
        s = self.streams(audio, phonemes, blink)
        d_lip_full = torch.zeros_like(s["d_exp"]).index_add(2, self.lip_vertices, s["d_lip"])
        deform = d_lip_full + s["d_exp"]
        if self.cfg.closure_blend > 0:
            w = (self.cfg.closure_blend * self.closure_weights(phonemes))[..., None, None]  # [B, T, 1, 1]
            lips = deform[:, :, self.lip_vertices]
            pull = w * (self.closure_pose - lips)  # [B, T, L, 3]
            deform = deform.index_add(2, self.lip_vertices, pull)
        return deform, s["g"].mean(-1)
