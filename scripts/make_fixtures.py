"""Build the committed test fixtures in tests/fixtures/ (see tests/fixtures/README.md).

    .venv/bin/python -P scripts/make_fixtures.py [--out tests/fixtures]

Everything is made from material the repository itself ships and may redistribute:
- speech/peter.flac + .txt, speech/mother.flac + .txt: the two sentences of the shipped demo speech
  (exported_models/speech/demo.wav, synthesised with espeak-ng by scripts/make_demo_speech.sh), cut
  at the pause between them; 22.05 kHz mono FLAC, each with its exact transcript.
- face_25fps.mp4: the shipped avatar (exported_models/obama) rendered by our own player on the demo
  speech, the first 4.4 s (110 frames), 256x256 H.264, 25 fps, the speech inside as AAC (the format
  of the field's HDTF clips).
- face_30fps_silent.mp4 + face.wav: the same frames at 30 fps (every 5th frame shown twice) without
  an audio track, the same speech beside it as a 16 kHz mono WAV (the other input path of
  pdgs-prepare: another frame rate, audio given as a separate file).

The script then checks what the tests rely on: mediapipe's face mesh finds the face on every frame
of both videos, and the speech files decode to the lengths written down. It needs the repository's
venv (the player, mediapipe, imageio-ffmpeg) and nothing else: no setup.sh, no ../shared. It is
deterministic for a given player, lavapipe and ffmpeg (single-threaded x264, bit-exact flags,
no metadata); it prints each file's size and sha256.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import soundfile

from pdgs import timebase

REPO = Path(__file__).resolve().parents[1]
AVATAR = REPO / "exported_models" / "obama"
DEMO_WAV = REPO / "exported_models" / "speech" / "demo.wav"
DEMO_TXT = REPO / "exported_models" / "speech" / "demo.txt"

FPS = timebase.FPS  # the player's frame rate
VIDEO_FRAMES = 110  # 4.4 s: the tests prepare 4 s (HDTF-style) and 3 s (30 fps + WAV)
PAD_S = 0.15  # silence kept around each cut sentence


def ffmpeg() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def run(cmd: list[str]) -> None:
    subprocess.run(cmd, check=True)


def sentence_gap(y: np.ndarray, sr: int) -> int:
    """The sample in the middle of the longest quiet stretch (20 ms frames 35 dB below the loudest)
    away from both ends: where one sentence ends and the next begins."""
    hop = sr // 50
    frames = y[: y.size // hop * hop].reshape(-1, hop)
    rms = np.sqrt((frames.astype(np.float64) ** 2).mean(axis=1))
    quiet = 20 * np.log10(rms / rms.max() + 1e-12) < -35
    best, best_len, start = None, 0, None
    for i, q in enumerate([*quiet.tolist(), False]):
        if q and start is None:
            start = i
        elif not q and start is not None:
            if start > 0 and i < quiet.size and i - start > best_len:  # interior runs only
                best, best_len = (start + i) // 2, i - start
            start = None
    if best is None or best_len < 5:
        raise SystemExit("make_fixtures: no pause between the demo sentences found")
    return best * hop


def voiced_bounds(y: np.ndarray, sr: int) -> tuple[int, int]:
    hop = sr // 50
    frames = y[: y.size // hop * hop].reshape(-1, hop)
    rms = np.sqrt((frames.astype(np.float64) ** 2).mean(axis=1))
    loud = np.flatnonzero(20 * np.log10(rms / rms.max() + 1e-12) > -35)
    pad = int(PAD_S * sr)
    return max(0, loud[0] * hop - pad), min(y.size, (loud[-1] + 1) * hop + pad)


def make_speech(out: Path) -> None:
    y, sr = soundfile.read(str(DEMO_WAV), dtype="float32")
    assert y.ndim == 1, "demo.wav is mono"
    sentences = [s.strip() + "." for s in DEMO_TXT.read_text().strip().split(".") if s.strip()]
    assert len(sentences) == 2, sentences
    cut = sentence_gap(y, sr)
    (out / "speech").mkdir(parents=True, exist_ok=True)
    for name, part, text in (("peter", y[:cut], sentences[0]), ("mother", y[cut:], sentences[1])):
        a, b = voiced_bounds(part, sr)
        soundfile.write(str(out / "speech" / f"{name}.flac"), part[a:b], sr, subtype="PCM_16", format="FLAC")
        (out / "speech" / f"{name}.txt").write_text(text + "\n")


def render_frames(tmp: Path) -> Path:
    frames = tmp / "frames"
    run([sys.executable, "-m", "pdgs.player.cli", str(AVATAR), "--audio", str(DEMO_WAV),
         "--transcript", str(DEMO_TXT), "--frames", str(frames)])
    pngs = sorted(frames.glob("frame_*.png"))
    if len(pngs) < VIDEO_FRAMES:
        raise SystemExit(f"make_fixtures: the player wrote {len(pngs)} frames, {VIDEO_FRAMES} needed")
    return frames


BITEXACT = ["-map_metadata", "-1", "-fflags", "+bitexact", "-flags:v", "+bitexact", "-flags:a", "+bitexact"]
X264 = ["-c:v", "libx264", "-preset", "medium", "-crf", "20", "-pix_fmt", "yuv420p", "-threads", "1",
        "-x264-params", "threads=1"]


def make_videos(out: Path, frames: Path, tmp: Path) -> None:
    seconds = VIDEO_FRAMES / FPS
    y, sr = soundfile.read(str(DEMO_WAV), dtype="float32")
    speech = tmp / "speech.wav"
    soundfile.write(str(speech), y[: round(seconds * sr)], sr, subtype="PCM_16")
    pattern = str(frames / "frame_%06d.png")
    run([ffmpeg(), "-v", "error", "-y", "-framerate", str(FPS), "-i", pattern, "-i", str(speech),
         "-frames:v", str(VIDEO_FRAMES), *X264, "-c:a", "aac", "-b:a", "64k", "-ac", "1", "-t", f"{seconds}",
         *BITEXACT, str(out / "face_25fps.mp4")])
    run([ffmpeg(), "-v", "error", "-y", "-framerate", str(FPS), "-i", pattern, "-vf", "fps=30",
         "-t", f"{seconds}", "-an", *X264, *BITEXACT, str(out / "face_30fps_silent.mp4")])
    from pdgs.features import load_audio, write_wav16

    write_wav16(out / "face.wav", load_audio(speech, sr=timebase.SAMPLE_RATE))


def check(out: Path) -> None:
    import cv2
    import mediapipe as mp

    for name, fps in (("face_25fps.mp4", 25), ("face_30fps_silent.mp4", 30)):
        cap = cv2.VideoCapture(str(out / name))
        assert round(cap.get(cv2.CAP_PROP_FPS)) == fps, name
        found = total = 0
        with mp.solutions.face_mesh.FaceMesh(static_image_mode=False, max_num_faces=1,
                                             refine_landmarks=True) as mesh:
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                total += 1
                found += mesh.process(np.ascontiguousarray(bgr[:, :, ::-1])).multi_face_landmarks is not None
        cap.release()
        if total < 4 * fps or found != total:
            raise SystemExit(f"make_fixtures: {name}: face found on {found} of {total} frames")
        print(f"{name}: {total} frames, face on every frame")
    from pdgs.features import load_audio

    for path in sorted((out / "speech").glob("*.flac")) + [out / "face.wav"]:
        print(f"{path.relative_to(out)}: {load_audio(path).size / timebase.SAMPLE_RATE:.2f} s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "tests" / "fixtures")
    args = parser.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    make_speech(out)
    with tempfile.TemporaryDirectory() as tmp:
        frames = render_frames(Path(tmp))
        make_videos(out, frames, Path(tmp))
    check(out)
    for path in sorted(p for p in out.rglob("*") if p.is_file() and p.suffix != ".md"):
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        print(f"{path.stat().st_size:>8}  {digest}  {path.relative_to(out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
