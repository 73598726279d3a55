"""`pdgs-play BUNDLE --audio SPEECH --web DIR`: a static page that plays one utterance in the browser
(WebGPU, the same shaders as the Python player), from any static file server: the folder holds the
page, the renderer's modules, the shaders composed from this package, the avatar's arrays, every
frame's motion and the sound (docs/player.md, "A static page"). Written atomically, as a whole."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pdgs.player import motion_frames, web_assets
from pdgs.timebase import SAMPLE_RATE

PAGE_TEMPLATE = "static.html"
PAGE_SCRIPT = "static.js"
PLAY_KIND = "pdgs-web-play"
PLAY_VERSION = 1


def write_folder(out_dir: str | os.PathLike, meta: dict, arrays: dict[str, np.ndarray], frames: list[bytes],
                 fps: float, audio: np.ndarray | None = None, sample_rate: int = SAMPLE_RATE) -> Path:
    """Write the page's folder: index.html, the modules, shaders.json, avatar.json + avatar.bin,
    motion.bin (the motion frames one after another, all the same size), play.json, speech.wav
    (audio [S] float32 in [-1, 1], when given). -> the folder."""
    from pdgs.atomic import atomic_dir

    sizes = {len(f) for f in frames}
    if len(sizes) > 1:
        raise ValueError(f"motion frames of different sizes {sorted(sizes)}")
    doc, blob = web_assets.encode_avatar(meta, arrays)
    play = {"kind": PLAY_KIND, "version": PLAY_VERSION, "fps": fps, "frames": len(frames),
            "frame_bytes": sizes.pop() if sizes else 0, "motion": "motion.bin", "avatar": "avatar.json",
            "shaders": "shaders.json", "audio": "speech.wav" if audio is not None else None,
            "name": meta.get("name", "")}
    with atomic_dir(out_dir) as tmp:
        (tmp / "index.html").write_bytes(web_assets.script_bytes(PAGE_TEMPLATE))
        for name in (*web_assets.SCRIPT_FILES, PAGE_SCRIPT):
            (tmp / name).write_bytes(web_assets.script_bytes(name))
        (tmp / "shaders.json").write_bytes(web_assets.shader_manifest_bytes())
        (tmp / "avatar.json").write_bytes(doc)
        (tmp / "avatar.bin").write_bytes(blob)
        (tmp / "motion.bin").write_bytes(b"".join(frames))
        (tmp / "play.json").write_text(json.dumps(play, indent=1))
        if audio is not None:
            import soundfile

            soundfile.write(str(tmp / "speech.wav"), np.clip(np.asarray(audio, np.float32), -1.0, 1.0), sample_rate,
                            subtype="PCM_16")
    return Path(out_dir)


def motion_frames_of(deform: np.ndarray, poses: np.ndarray, torso: np.ndarray) -> list[bytes]:
    """deform [T, V, 3], poses [T, 4, 4], torso [T, 3, 4] -> T motion frames (float32, no sound)."""
    return [motion_frames.encode(t, deform[t], poses[t], torso[t]) for t in range(len(deform))]


def write_page(bundle_path, audio_path, out_dir, transcript=None, textgrid=None, pose_mode: str = "loop",
               asr=None, asr_model=None, log=None, scale: int = 1) -> Path:
    """Speech through a bundle into a static page folder (the motion of every frame, as pdgs-play
    computes it for an mp4)."""
    import sys

    from pdgs.errors import FormatError
    from pdgs.player.bundle import load_bundle
    from pdgs.player.play import Performance, prepare_motion
    from pdgs.player.speech import prepare_speech
    from pdgs.timebase import FPS

    log = sys.stderr if log is None else log
    bundle = load_bundle(bundle_path)
    if abs(bundle.fps - FPS) > 1e-9:
        raise FormatError(f"{bundle.root}: fps {bundle.fps:g}; this player plays {FPS} fps bundles")
    speech = prepare_speech(audio_path, transcript, textgrid, asr, asr_model)
    for w in speech.phoneme_info.get("warnings", []):
        print(f"pdgs-play: warning: {w}", file=log)
    deform, poses, torso, _ = prepare_motion(bundle, speech, pose_mode, Performance())
    meta, arrays = web_assets.bundle_scene(bundle, scale)
    return write_folder(out_dir, meta, arrays, motion_frames_of(deform, poses, torso), FPS, speech.audio)
