"""Audio loading and the log-mel features the player shares with the trainer."""


import numpy as np
import pytest
import soundfile

from pdgs.errors import PdgsError
from pdgs.features import FEATURE_VERSION, compute_features, feature_info, load_audio, n_frames_for

from media import FACE_VIDEO


def test_shape_and_frame_count():
    x = np.zeros(16000, np.float32)
    f = compute_features(x)
    assert f.shape == (25, 4, 81) and f.dtype == np.float32
    assert compute_features(np.zeros(641, np.float32)).shape == (2, 4, 81)
    assert compute_features(x, n_frames=30).shape == (30, 4, 81)
    assert n_frames_for(640) == 1 and n_frames_for(641) == 2
    assert feature_info()["feature_version"] == FEATURE_VERSION


def test_tone_lands_in_the_right_band_and_frame():
    sr = 16000
    t = np.arange(sr) / sr
    x = np.zeros(sr, np.float32)
    x[8000:8640] = 0.5 * np.sin(2 * np.pi * 1000 * t[8000:8640])  # frame 12.5 -> video frame 12
    f = compute_features(x)
    energy = f[:, :, 80].mean(axis=1)
    assert int(np.argmax(energy)) == 12
    band = int(np.argmax(f[12, 1, :80]))
    assert 20 < band < 40  # 1 kHz on an HTK mel scale from 20 Hz to 7.6 kHz


def test_features_are_local_in_time():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 0.1, 16000).astype(np.float32)
    a, b = compute_features(x), compute_features(x[:8000])
    assert np.allclose(a[:12], b[:12], atol=1e-4)  # a frame only sees +-20 ms of its window


def test_features_in_blocks_equal_one_pass(monkeypatch):
    # compute_features works in blocks of rows (memory flat in the length): block edges change nothing
    from pdgs.features import mel
    x = np.random.default_rng(1).normal(0, 0.1, 16000).astype(np.float32)
    whole = compute_features(x)
    monkeypatch.setattr(mel, "ROW_BLOCK", 7)  # 100 rows: 14 full blocks and a short one
    np.testing.assert_allclose(compute_features(x), whole, rtol=0, atol=1e-5)


def test_load_audio_rates_and_channels(tmp_path):
    sr = 44100
    t = np.arange(sr) / sr
    stereo = np.stack([np.sin(2 * np.pi * 440 * t), np.sin(2 * np.pi * 440 * t)], 1) * 0.3
    for rate in (16000, 22050, 44100):
        p = tmp_path / f"s{rate}.wav"
        soundfile.write(p, stereo[: rate], rate)
        y = load_audio(p)
        assert y.dtype == np.float32 and y.ndim == 1
        assert abs(y.size - 16000 * (rate / sr) * (sr / rate)) < 40
        assert 0.25 < np.abs(y).max() < 0.35
    flac = tmp_path / "m.flac"
    soundfile.write(flac, stereo[:22050, 0], 22050)
    assert abs(load_audio(flac).size - 16000) < 40


def test_load_audio_errors(tmp_path):
    with pytest.raises(PdgsError, match="not found"):
        load_audio(tmp_path / "nope.wav")
    (tmp_path / "empty.wav").write_bytes(b"")
    with pytest.raises(PdgsError, match="empty"):
        load_audio(tmp_path / "empty.wav")
    (tmp_path / "junk.wav").write_bytes(b"not audio at all" * 10)
    with pytest.raises(PdgsError):
        load_audio(tmp_path / "junk.wav")


def test_load_audio_from_video_container():
    y = load_audio(FACE_VIDEO)  # AAC, 22.05 kHz mono, inside an mp4
    assert abs(y.size / 16000 - 4.4) < 0.05 and np.abs(y).max() > 0.1


def test_load_audio_pads_an_audio_stream_that_starts_late(tmp_path):
    # the same mp4 with its audio stream shifted 0.4 s later (stream copy): the audio must still
    # start at the video's time 0 (silence first) and span the video, not be 0.4 s early and short
    import subprocess

    from pdgs.features.audio import ffmpeg_exe
    late = tmp_path / "late.mp4"
    subprocess.run([ffmpeg_exe(), "-v", "error", "-i", str(FACE_VIDEO), "-itsoffset", "0.4", "-i", str(FACE_VIDEO),
                    "-map", "0:v", "-map", "1:a", "-c", "copy", "-shortest", str(late)], check=True)
    y, ref = load_audio(late), load_audio(FACE_VIDEO)
    assert abs(y.size - ref.size) < 640  # within a frame of the original length
    assert np.abs(y[:5600]).max() < 1e-4  # the first 0.35 s (0.4 s less AAC priming) silent
    lag = int(np.argmax(np.correlate(y[:16000], ref[:8000], "valid")))
    assert abs(lag - 6400) < 1000  # the speech 0.4 s later than in the original


def test_streamed_features_equal_the_offline_ones_in_any_chunking():
    # issue 13: live playback computes the features as the samples arrive; in random chunk sizes
    # (1 sample to 0.3 s) they are the offline features of the whole audio, frame by frame
    from pdgs.features.stream import FeatureStream
    rng = np.random.default_rng(3)
    x = (rng.normal(0, 0.1, 16000 * 3 + 123) * np.sin(np.arange(16000 * 3 + 123) / 900.0)).astype(np.float32)
    offline = compute_features(x)
    for trial in range(3):
        stream, got, pos = FeatureStream(), [], 0
        while pos < x.size:
            n = int(rng.integers(1, 4800)) if trial else 1 + pos % 7  # trial 0: tiny chunks
            got.append(stream.push(x[pos:pos + n]))
            pos = min(x.size, pos + n)
            ready = sum(len(g) for g in got)
            assert ready == stream.frames_out and (ready == 0 or stream.ready_after(ready - 1) <= pos)
            assert stream.ready_after(ready) > pos  # nothing held back that could have come out
        got.append(stream.flush())
        streamed = np.concatenate(got)
        assert streamed.shape == offline.shape
        np.testing.assert_allclose(streamed, offline, rtol=0, atol=1e-5)
    assert FeatureStream().flush().shape == (0, 4, 81)
