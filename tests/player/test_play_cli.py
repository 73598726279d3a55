"""`pdgs-play BUNDLE --audio ...` end to end: checkpoint -> export -> mp4 with one frame per 40 ms
and the speech muxed in, PNG frames, a real window under Xvfb, one-line errors that leave nothing
behind, and no torch in the player's process."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pdgs.features import load_audio
from pdgs.player.cli import main
from pdgs.player.gpu.context import adapter_available

from media import SPEECH

pytestmark = pytest.mark.skipif(not adapter_available(), reason="no wgpu adapter (install mesa-vulkan-drivers)")


def _probe(path) -> tuple[int, float, str]:
    """-> (video frames, container seconds, ffmpeg -i stderr)."""
    import imageio_ffmpeg

    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    info = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                          capture_output=True, text=True).stderr
    h, m, s = re.search(r"Duration: (\d+):(\d+):([\d.]+)", info).groups()
    return frames, int(h) * 3600 + int(m) * 60 + float(s), info


@pytest.fixture(scope="module")
def speech():
    """The committed sentences (tests/fixtures/speech): FLAC, 22.05 kHz mono, each with its .txt."""
    return SPEECH


def test_round_trip_with_a_transcript(tiny_bundle, speech, tmp_path, capsys):
    out = tmp_path / "out.mp4"
    audio = speech / "peter.flac"
    assert main([str(tiny_bundle[1]), "--audio", str(audio), "--transcript", str(speech / "peter.txt"),
                 "--out", str(out), "--profile"]) == 0
    samples = load_audio(audio).size
    frames, seconds, info = _probe(out)
    assert frames == -(-samples // 640)
    assert abs(seconds - samples / 16000) <= 0.04
    assert re.search(r"Stream #0:\d.*Audio: aac", info)
    err = capsys.readouterr().err
    for stage in ("features", "phonemes", "motion", "gpu deform", "gpu rasterize", "composite", "encode"):
        assert stage in err
    assert [p.name for p in tmp_path.iterdir()] == ["out.mp4"]  # no temporary left


def test_round_trip_wav_without_transcript_still_pose(tiny_bundle, speech, tmp_path):
    # 44.1 kHz stereo: the player converts any rate and layout.
    import soundfile

    mono = load_audio(speech / "mother.flac", sr=44100)
    wav = tmp_path / "speech.wav"
    soundfile.write(str(wav), np.stack([mono, 0.5 * mono], 1), 44100)
    out = tmp_path / "still.mp4"
    assert main([str(tiny_bundle[1]), "--audio", str(wav), "--pose", "still", "--out", str(out)]) == 0
    samples = load_audio(wav).size
    frames, seconds, info = _probe(out)
    assert frames == -(-samples // 640) and abs(seconds - samples / 16000) <= 0.04
    assert "Audio: aac" in info


def test_frames_folder_without_torch(tiny_bundle, speech, tmp_path):
    out = tmp_path / "frames"
    code = (
        "import sys\n"
        "from pdgs.player.cli import main\n"
        f"rc = main([{str(tiny_bundle[1])!r}, '--audio', {str(speech / 'peter.flac')!r}, '--transcript', "
        f"{str(speech / 'peter.txt')!r}, '--frames', {str(out)!r}])\n"
        "assert rc == 0, rc\n"
        "assert 'torch' not in sys.modules, 'the player imported torch'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=600)
    pngs = sorted(out.iterdir())
    assert len(pngs) == -(-load_audio(speech / "peter.flac").size // 640)
    assert all(p.name.startswith("frame_") and p.suffix == ".png" for p in pngs)


def _altered(bundle):
    path = bundle / "binding.npz"
    data = bytearray(path.read_bytes())
    data[100] ^= 1
    path.write_bytes(bytes(data))


def _version(bundle):
    m = json.loads((bundle / "bundle.json").read_text())
    m["format_version"] = 7
    (bundle / "bundle.json").write_text(json.dumps(m))


@pytest.mark.parametrize("case,pattern", [
    ("missing_file", r"motion.onnx: missing bundle file"),
    ("altered_file", r"binding.npz: sha256 differs"),
    ("format_version", r"format_version 7 is not supported"),
    ("unreadable_audio", r"speech.wav"),
    ("empty_audio", r"empty"),
    ("no_bundle", r"bundle folder not found"),
])
def test_bad_input_is_one_line_and_leaves_nothing(tiny_bundle, speech, tmp_path, capsys, case, pattern):
    bundle = tmp_path / "bundle"
    shutil.copytree(tiny_bundle[1], bundle)
    audio = tmp_path / "speech.wav"
    shutil.copy(speech / "peter.flac", tmp_path / "speech.flac")
    audio = tmp_path / "speech.flac"
    if case == "missing_file":
        (bundle / "motion.onnx").unlink()
    elif case == "altered_file":
        _altered(bundle)
    elif case == "format_version":
        _version(bundle)
    elif case == "unreadable_audio":
        audio = tmp_path / "speech.wav"
        audio.write_bytes(b"RIFF....WAVEfmt garbage" * 50)
    elif case == "empty_audio":
        audio = tmp_path / "speech.wav"
        audio.write_bytes(b"")
    elif case == "no_bundle":
        shutil.rmtree(bundle)
    outdir = tmp_path / "outputs"
    outdir.mkdir()
    before = sorted(p.name for p in outdir.iterdir())
    assert main([str(bundle), "--audio", str(audio), "--out", str(outdir / "out.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pdgs-play: error: "), err
    assert re.search(pattern, err[0]), err[0]
    assert sorted(p.name for p in outdir.iterdir()) == before
    assert main([str(bundle), "--audio", str(audio), "--frames", str(outdir / "frames")]) == 2
    assert not (outdir / "frames").exists()


def test_window_without_a_display_is_one_line(tiny_bundle, speech):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "pdgs.player.cli", str(tiny_bundle[1]), "--audio",
                        str(speech / "peter.flac"), "--transcript", str(speech / "peter.txt"), "--window"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("pdgs-play")]
    assert lines == [lines[0]] and "needs a display" in lines[0]


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="xvfb-run not installed (apt-get install xvfb)")
def test_window_plays_in_real_time_under_xvfb(tiny_bundle, speech):
    r = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-m", "pdgs.player.cli",
                        str(tiny_bundle[1]), "--audio", str(speech / "peter.flac"), "--transcript",
                        str(speech / "peter.txt"), "--window", "--profile"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r"(\d+) frames, ([\d.]+) frames/s", r.stderr)
    assert m and int(m.group(1)) >= 1, r.stderr[-2000:]
    seconds = load_audio(speech / "peter.flac").size / 16000
    took = re.search(r"window\s+([\d.]+)", r.stderr)
    assert took and abs(float(took.group(1)) / 1000 - seconds) < 1.0, r.stderr[-2000:]


@pytest.mark.parametrize("phones", ["recognised", "text"])
def test_live_from_stdin_to_mp4_with_a_stall(phones, tiny_bundle, tmp_path):
    """`pdgs-play BUNDLE --live - --out X.mp4` (issue 13): raw PCM on stdin at real-time pace with a
    1.5 s stall; the mp4's sound is what was fed (speech, silence, speech), its frames cover it, the
    stall showed the rest face, and the latency line is printed. Nothing but the mp4 is left. With
    `--transcript` the phones are aligned to its text as the speech comes (the TTS case)."""
    import time

    audio = load_audio(SPEECH / "peter.flac")[:16000 * 2]
    pcm = (np.clip(audio, -1, 1) * 32767).astype("<i2")
    out = tmp_path / "live.mp4"
    text = ["--transcript", str(SPEECH / "peter.txt")] if phones == "text" else []
    proc = subprocess.Popen([sys.executable, "-P", "-m", "pdgs.player.cli", str(tiny_bundle[1]), "--live", "-",
                             "--out", str(out), "--pose", "still", *text],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    for raw in proc.stderr:  # the player says when it listens: feed from then on, in real time
        if b"waiting for speech" in raw:
            assert (b"aligned to the text" in raw) == (phones == "text"), raw
            break
    t0, sent = time.perf_counter(), 0
    for part, pause in ((pcm[:16000], 1.5), (pcm[16000:], 0.0)):
        for i in range(0, part.size, 320):
            proc.stdin.write(part[i:i + 320].tobytes())
            proc.stdin.flush()
            sent += 320
            time.sleep(max(0.0, t0 + sent / 16000 - time.perf_counter()))
        time.sleep(pause)
        t0 += pause
    proc.stdin.close()
    err = proc.stderr.read().decode(errors="replace")
    assert proc.wait(timeout=120) == 0, err[-2000:]
    summary = [ln for ln in err.splitlines() if "lips behind the speech" in ln]
    assert summary, err[-2000:]
    assert int(summary[0].rsplit("; ", 1)[1].split()[0]) >= 15  # rest frames: the stall showed the rest face
    frames, seconds, info = _probe(out)
    assert 3.0 <= frames / 25 <= 4.0 and abs(seconds - frames / 25) <= 0.1  # 2 s of speech + the stall
    assert re.search(r"Stream #0:\d.*Audio: aac", info)
    sound = load_audio(out)
    loud = np.abs(sound) > 0.02
    assert loud[:16000].any() and loud[-12000:].any() and not loud[20000:32000].any()  # speech, silence, speech
    assert [p.name for p in tmp_path.iterdir()] == ["live.mp4"]


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="xvfb-run not installed (apt-get install xvfb)")
def test_live_window_under_xvfb(tiny_bundle):
    """`pdgs-play BUNDLE --live - --window`: PCM on stdin in real time, frames shown in a window
    (Xvfb) as they come, the run ends with the input."""
    import time

    audio = load_audio(SPEECH / "peter.flac")[:16000 * 2]
    pcm = (np.clip(audio, -1, 1) * 32767).astype("<i2")
    proc = subprocess.Popen(["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-P", "-m",
                             "pdgs.player.cli", str(tiny_bundle[1]), "--live", "-", "--window"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    for raw in proc.stderr:
        if b"waiting for speech" in raw:
            break
    t0 = time.perf_counter()
    for i in range(0, pcm.size, 320):
        proc.stdin.write(pcm[i:i + 320].tobytes())
        proc.stdin.flush()
        time.sleep(max(0.0, t0 + (i + 320) / 16000 - time.perf_counter()))
    proc.stdin.close()
    err = proc.stderr.read().decode(errors="replace")
    assert proc.wait(timeout=120) == 0, err[-2000:]
    summary = [ln for ln in err.splitlines() if "lips behind the speech" in ln]
    assert summary, err[-2000:]
    assert int(summary[0].split("live: ")[1].split()[0]) >= 5, err[-2000:]  # shown (a busy CPU skips some)
