"""Live playback's motion (issue 13): samples in any chunking -> the same deformations as offline,
each frame out as soon as the inputs of frame t + lookahead are in; a bundle trained with
--lookahead records it and the live path waits only that long; the live phone recogniser's delay is
bounded and its tokens follow the offline recogniser."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pdgs.features import compute_features, load_audio
from pdgs.phonemes import BILABIALS, clean_intervals, phone_to_id, tokens_for_frames
from pdgs.player.bundle import load_bundle
from pdgs.player.live import GivenTokens, LiveMotion
from pdgs.player.motion import MotionModel, loop_index, ping_pong, playback_tracks

from media import SPEECH


@pytest.fixture(scope="module")
def lookahead_bundle(obama, tmp_path_factory):
    """A tiny run trained with `--lookahead 3 --phoneme-lookahead 1` (pdgs-train's motion.lookahead,
    motion.phoneme_lookahead) and its bundle."""
    from tiny_config import nudged_bundle, tiny

    cfg = tiny(canonical=2, joint=2)
    cfg = dataclasses.replace(cfg, motion=dataclasses.replace(cfg.motion, lookahead=3, phoneme_lookahead=1))
    return nudged_bundle(obama, tmp_path_factory.mktemp("lookahead_bundle"), cfg)[1]


def _stream(live: LiveMotion, audio: np.ndarray, rng) -> tuple[list, list[int]]:
    """Push audio in random chunks; -> frames, and for each frame the samples in when it came out."""
    frames, arrived, pos = [], [], 0
    while pos < audio.size:
        n = int(rng.integers(50, 3000))
        got = live.push(audio[pos:pos + n])
        pos = min(audio.size, pos + n)
        frames += got
        arrived += [pos] * len(got)
    got = live.flush()
    return frames + got, arrived + [audio.size] * len(got)


@pytest.mark.parametrize("which", ["symmetric", "lookahead"])
def test_live_motion_equals_offline_and_waits_only_for_the_lookahead(which, tiny_bundle, lookahead_bundle):
    b = load_bundle(tiny_bundle[1] if which == "symmetric" else lookahead_bundle)
    assert (b.lookahead, b.history, b.phoneme_lookahead) == ((15, 15, 3) if which == "symmetric" else (3, 27, 1))
    audio = load_audio(SPEECH / "peter.flac")
    feats = compute_features(audio)
    t = len(feats)
    tokens = (np.arange(t) * 7 % 41).astype(np.int16)  # any tokens: the motion path is under test
    _, blink = playback_tracks(b, t, "loop")
    offline, _ = MotionModel.of(b).run(feats, tokens, blink)
    frames, arrived = _stream(LiveMotion(b, phones=GivenTokens(tokens)), audio, np.random.default_rng(0))
    assert [f.index for f in frames] == list(range(t))
    live = np.stack([f.deform for f in frames])
    assert np.abs(offline).max() > 1e-4
    np.testing.assert_allclose(live, offline, rtol=0, atol=1e-5)
    # frame i comes out once frame i + lookahead's features are complete (640 (i + L) + 760 samples)
    # and the token of its centre has arrived; no later than one chunk after that
    for f, pos in zip(frames, arrived, strict=True):
        need = min(audio.size, 640 * (f.index + b.lookahead) + 760)
        assert pos >= need or pos == audio.size, (f.index, pos, need)
        assert pos < need + 3000 or pos == audio.size


class _LateTokens(GivenTokens):
    """Tokens released `late` frames after their centre's samples (a slow phone source)."""

    def __init__(self, tokens, late: int):
        super().__init__(tokens)
        self.late = late

    def tokens(self):
        n = len(self._tokens) if self._ended else min(len(self._tokens), (self.samples_in - 320) // 640 + 1 - self.late)
        out = self._tokens[self.frames_out:max(self.frames_out, n)]
        self.frames_out += len(out)
        return out


def test_a_short_phoneme_lookahead_lets_frames_out_before_later_tokens(lookahead_bundle):
    """With phoneme_lookahead 1 < lookahead 3 a frame waits for the token one frame ahead only: with
    tokens 6 frames late, frame i comes once token i + 1 is in, and equals the offline motion."""
    b = load_bundle(lookahead_bundle)
    audio = load_audio(SPEECH / "peter.flac")
    feats = compute_features(audio)
    tokens = (np.arange(len(feats)) * 3 % 41).astype(np.int16)
    _, blink = playback_tracks(b, len(feats), "loop")
    offline, _ = MotionModel.of(b).run(feats, tokens, blink)
    frames, arrived = _stream(LiveMotion(b, phones=_LateTokens(tokens, 6)), audio, np.random.default_rng(3))
    np.testing.assert_allclose(np.stack([f.deform for f in frames]), offline, rtol=0, atol=1e-5)
    for f, pos in zip(frames, arrived, strict=True):
        if pos == audio.size:
            continue
        token_in = 640 * (f.index + 1 + 6) + 320  # the samples that release token i + 1
        assert pos >= token_in and pos < max(token_in, 640 * (f.index + 3) + 760) + 3000, (f.index, pos)


def test_samples_heard_ahead_give_the_same_frames(tiny_bundle):
    """A TTS sends faster than real time: LiveMotion.hear gives the phone source the samples on
    arrival, push feeds the features at their time; the frames are the same as pushing alone."""
    b = load_bundle(tiny_bundle[1])
    audio = load_audio(SPEECH / "peter.flac")
    tokens = (np.arange(-(-audio.size // 640)) * 5 % 41).astype(np.int16)
    plain, _ = _stream(LiveMotion(b, phones=GivenTokens(tokens)), audio, np.random.default_rng(1))
    ahead = LiveMotion(b, phones=GivenTokens(tokens))
    ahead.hear(audio[: audio.size // 2])
    ahead.hear(audio[audio.size // 2:])
    early, _ = _stream(ahead, audio, np.random.default_rng(2))
    assert [f.index for f in early] == [f.index for f in plain]
    np.testing.assert_allclose(np.stack([f.deform for f in early]), np.stack([f.deform for f in plain]),
                               rtol=0, atol=1e-5)  # the same up to the blocks' float rounding
    assert ahead.phones.samples_in == audio.size  # each sample heard once


def test_loop_index_is_ping_pong():
    idx = ping_pong(100, 3, 11)
    assert [loop_index(k, 3, 11) for k in range(100)] == idx.tolist()
    assert loop_index(7, 4, 5) == 4


def test_live_phones_have_a_bounded_delay_and_follow_offline_recognition():
    from pdgs.phonemes.live import LivePhones
    from pdgs.phonemes.sphinx import recognize_phones

    audio = load_audio(SPEECH / "peter.flac")
    t = -(-audio.size // 640)
    offline = tokens_for_frames(clean_intervals(recognize_phones(audio), audio.size / 16000), t)
    phones = LivePhones(commit_delay_s=0.2)
    got = []
    for pos in range(0, audio.size, 640):  # 40 ms chunks, as a microphone delivers them
        phones.push(audio[pos:pos + 640])
        got.append(phones.tokens())
    phones.flush()
    got.append(phones.tokens())
    live = np.concatenate(got)
    assert len(live) == t
    delays = np.array(phones.delays_s[: t - 10])  # the last frames come at flush
    assert delays.max() <= 0.2 + 0.04 + 0.02 + 1e-6  # the commit delay, a chunk, the frame's half
    # measured 0.48: live decoding normalises the cepstra as it goes, the offline pass over the whole
    # utterance (docs/live.md); all-silence tokens would agree on ~0.2, random ones on ~0.03
    assert np.mean(live == offline) > 0.4
    bilabial = [phone_to_id(p) for p in BILABIALS]
    assert np.isin(live, bilabial).any()  # "Peter Piper picked ..." has its /p/s live too


def test_live_motion_switches_to_the_text_aligner_only_before_any_audio(tiny_bundle):
    from pdgs.errors import PdgsError
    from pdgs.phonemes.live import LivePhones
    from pdgs.phonemes.text_live import TextPhones

    b = load_bundle(tiny_bundle[1])
    live = LiveMotion(b, phones=LivePhones(commit_delay_s=0.15), phone_delay_s=0.15)
    live.push_text("Peter Piper", 0)
    assert isinstance(live.phones, TextPhones) and live.phones.commit_delay_s == 0.15
    default = LiveMotion(b)  # no delay given: the text aligner's own (words wait longer than phones)
    default.push_text("Peter Piper", 0)
    assert default.phones.commit_delay_s == 0.2
    late = LiveMotion(b, phones=LivePhones())
    late.push(np.zeros(640, np.float32))
    with pytest.raises(PdgsError, match="before the first audio"):
        late.push_text("Peter Piper", 640)


class _PacedSource:
    """Pushes `parts` (audio arrays) in 20 ms chunks at real-time pace with `pause_s` between them;
    `stamp`: as the player's sources, with their arrival times (live_play.Heard)."""

    def __init__(self, parts, pause_s, stamp=False):
        import queue
        import threading
        import time

        from pdgs.player.live_play import heard

        self.queue = queue.Queue()

        def run():
            t0, sent = time.perf_counter(), 0
            for k, part in enumerate(parts):
                for i in range(0, part.size, 320):
                    self.queue.put(heard(part[i:i + 320]) if stamp else part[i:i + 320])
                    sent += 320
                    time.sleep(max(0.0, t0 + sent / 16000 - time.perf_counter()))
                if k < len(parts) - 1:
                    time.sleep(pause_s)
                    t0 += pause_s
            self.queue.put(None)

        threading.Thread(target=run, daemon=True).start()


def test_live_loop_rests_in_a_stall_and_keeps_sound_and_frames_in_sync(tiny_bundle):
    from pdgs.player.live_play import LiveLoop

    b = load_bundle(tiny_bundle[1])
    audio = load_audio(SPEECH / "peter.flac")[:16000 * 2]
    t = 2 * 25
    loop = LiveLoop(LiveMotion(b, phones=GivenTokens(np.full(200, 5, np.int16))), stall_s=0.25)
    got = []
    rests = b.rest_mask == 1  # the mouth and lower face rest; the eyes go on (pdgs.pauses)
    loop.run(_PacedSource([audio[:16000], audio[16000:]], pause_s=1.5),
             lambda i, d, p, s, torso: got.append((i, d[rests], s)))
    idx = [g[0] for g in got]
    assert idx == list(range(len(got))) and len(got) >= t + 25  # the pause is on the timeline
    rest, hold = np.array(loop.rest), np.array(loop.hold)
    off_face = np.array([np.abs(g[1] - h * b.rest_face[rests]).max() for g, h in zip(got, hold, strict=True)])
    assert (rest == 0).sum() >= 20 and off_face[rest == 0].max() < 1e-7  # the rest face in the pause
    assert off_face[:20].min() > 0 and off_face[-10:].max() > 0  # moving before, and again after
    sound = np.concatenate([g[2] for g in got])
    # each frame carries its own 640 samples: the speech, the inserted silence, the speech again
    assert sound.size == 640 * len(got)
    np.testing.assert_allclose(sound[:16000], audio[:16000], atol=1e-6)
    lead = np.nonzero(audio[16000:])[0][0]  # the second part's own leading zeros
    resume = 16000 + np.nonzero(sound[16000:])[0][0] - lead
    assert resume >= 16000 * 2.0  # at least a second of inserted silence after the first second
    np.testing.assert_allclose(sound[resume:resume + 8000], audio[16000:24000], atol=1e-6)
    assert len(loop.latency_s) == len(got) and max(loop.latency_s) < 5.0


def test_live_loop_holds_the_silence_face_once_a_stall_lasts_a_second(tiny_bundle):
    """With a silence face in the bundle (pdgs.pauses), a 1.75 s stall's rested vertices go from the
    pause face to it once SILENCE_FRAMES quiet frames have come, as offline in a pause of a second."""
    import dataclasses

    from pdgs.pauses import SILENCE_FRAMES
    from pdgs.player.live_play import LiveLoop

    b = load_bundle(tiny_bundle[1])
    quiet = np.full((b.num_vertices, 3), 3e-3, np.float32)
    b = dataclasses.replace(b, silence_face=quiet)
    audio = load_audio(SPEECH / "peter.flac")[:16000 * 2]
    loop = LiveLoop(LiveMotion(b, phones=GivenTokens(np.full(200, 5, np.int16))), stall_s=0.25)
    got = []
    rests = b.rest_mask == 1
    loop.run(_PacedSource([audio[:16000], audio[16000:]], pause_s=2.0),
             lambda i, d, p, s, torso: got.append(d[rests]))
    rest, hold, silence = np.array(loop.rest), np.array(loop.hold), np.array(loop.silence)
    assert len(silence) == len(got) and silence[:20].max() == 0
    held = (rest == 0) & (silence == 1)
    assert held.sum() >= 5, (rest, silence)  # the stall lasts past a second of quiet frames
    first = int(np.argmax(silence > 0))
    assert first >= SILENCE_FRAMES  # not before a second of quiet has come
    off = np.array([np.abs(g - h * quiet[rests]).max() for g, h in zip(got, hold, strict=True)])
    assert off[held].max() < 1e-7  # the silence face where it holds


def test_a_loop_running_behind_still_puts_the_whole_stall_on_the_timeline(tiny_bundle):
    """A write that blocks across the end of a 1.5 s stall (a loaded machine: CI once wrote 0.8 s of
    it): the silence still lasts from the stall's start to the speech's arrival less the 0.25 s
    jitter allowance, because the samples carry their arrival times."""
    import time

    from pdgs.player.live_play import LiveLoop

    b = load_bundle(tiny_bundle[1])
    audio = load_audio(SPEECH / "peter.flac")[:16000 * 2]
    loop = LiveLoop(LiveMotion(b, phones=GivenTokens(np.full(200, 5, np.int16))), stall_s=0.25)
    got = []

    def write(i, d, p, s, torso):
        if i == 25:  # the first frame of the stall is written ~1.9 s in: blocked until past its end
            time.sleep(1.6)
        got.append(s)

    loop.run(_PacedSource([audio[:16000], audio[16000:]], pause_s=1.5, stamp=True), write)
    sound = np.concatenate(got)
    lead = np.nonzero(audio[16000:])[0][0]
    resume = 16000 + np.nonzero(sound[16000:])[0][0] - lead  # where the second second starts
    silence = (resume - 16000) / 16000
    assert 1.5 - 0.25 - 0.1 <= silence <= 1.5 + 0.05, silence  # before the arrival times: 0.68 s
    np.testing.assert_allclose(sound[resume:resume + 8000], audio[16000:24000], atol=1e-6)


def test_live_command_line_refuses_bad_input_in_one_line(tiny_bundle, tmp_path, capsys, monkeypatch):
    from pdgs.player.cli import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    b = str(tiny_bundle[1])
    blank = tmp_path.parent / "blank.txt"
    blank.write_text(" ... \n")
    for args, says in ((["--live", "radio", "--out", str(tmp_path / "x.mp4")], "--live takes '-'"),
                       (["--live", "-", "--window"], "--window needs a display"),
                       (["--live", "-", "--out", str(tmp_path / "x.mp4"), "--phone-delay", "5"], "--phone-delay"),
                       (["--live", "-", "--out", str(tmp_path / "x.mp4"), "--textgrid", "t.TextGrid"], "no --textgrid"),
                       (["--live", "-", "--out", str(tmp_path / "x.mp4"), "--transcript", "t.txt"], "not found"),
                       (["--live", "-", "--out", str(tmp_path / "x.mp4"), "--transcript", str(blank)], "no words")):
        assert main([b, *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("pdgs-play: error: ") and says in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_stdin_with_a_wav_header_is_read_or_refused_in_one_line():
    """`--live -` takes raw 16 kHz s16le; a WAV on stdin is read when it is 16 kHz mono 16-bit (its
    header skipped) and refused with what it is and how to convert it otherwise."""
    import io

    from pdgs.errors import PdgsError
    from pdgs.player.live_play import PcmSource

    def drain(data: bytes):
        src = PcmSource(io.BytesIO(data))
        items = []
        while True:
            item = src.queue.get(timeout=10)
            if item is None:
                return items
            items.append(item)

    def wav(rate: int, channels: int, samples: np.ndarray) -> bytes:
        buf = io.BytesIO()
        import soundfile

        soundfile.write(buf, samples.reshape(-1, channels), rate, subtype="PCM_16", format="WAV")
        return buf.getvalue()

    x = (np.sin(np.arange(1601) / 5.0) * 0.5).astype(np.float32)
    raw = (x * 32767).astype("<i2").tobytes()
    for data in (raw, wav(16000, 1, x)):
        got = np.concatenate([item.samples for item in drain(data)])
        assert got.size == x.size and np.abs(got - x).max() < 1e-3
    for rate, channels in ((44100, 1), (16000, 2)):
        items = drain(wav(rate, channels, np.tile(x, channels)))
        assert len(items) == 1 and isinstance(items[0], PdgsError)
        assert f"{rate} Hz, {channels} channel(s)" in str(items[0]) and "ffmpeg" in str(items[0])
    assert drain(raw[:1]) == []  # half a sample: nothing, and the end


def test_live_command_line_refuses_a_44k_wav_on_stdin_in_one_line(tiny_bundle, tmp_path, capsys, monkeypatch):
    import io
    import sys

    import soundfile

    from pdgs.player.cli import main

    buf = io.BytesIO()
    soundfile.write(buf, np.zeros(44100, np.float32), 44100, subtype="PCM_16", format="WAV")
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(buf.getvalue())))
    assert main([str(tiny_bundle[1]), "--live", "-", "--out", str(tmp_path / "x.mp4"), "--quiet"]) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error" in ln]
    assert len(err) == 1 and "stdin is a WAV of 44100 Hz" in err[0], err
    assert list(tmp_path.iterdir()) == []
