"""`pdgs-prepare` end to end on the committed face clips (tests/fixtures; and on a real HDTF clip
where ../shared/data is present), short excerpts at small sizes: every documented output with its
shape, self-consistent cameras, 30 -> 25 fps with the audio beside the video, skipping, and the
error paths."""

import json
import subprocess

import numpy as np
import pytest

from pdgs.camera import Camera
from pdgs.features import FEATURE_VERSION
from pdgs.features.audio import ffmpeg_exe
from pdgs.phonemes import BILABIALS, PHONES, phone_to_id
from pdgs.trainer.prepare.cli import main
from pdgs.trainer.prepare.dataset import FORMAT_VERSION, load_dataset
from pdgs.trainer.prepare.pipeline import STAGE_NAMES

from media import FACE_VIDEO, FACE_VIDEO_30FPS, SHARED, SPEECH, needs_shared

# The HDTF-style input (25 fps, the speech inside the file): the committed rendered clip, and a real
# HDTF clip (real footage, a real face) where ../shared/data is present.
CLIPS = {"fixture": FACE_VIDEO, "hdtf": SHARED / "video" / "hdtf_katiehill_8s.mp4"}


@pytest.fixture(scope="module", params=["fixture", pytest.param("hdtf", marks=needs_shared)])
def clip(request):
    return CLIPS[request.param]


@pytest.fixture(scope="module")
def hdtf(clip, tmp_path_factory):
    out = tmp_path_factory.mktemp("hdtf") / "ds"
    assert main([str(clip), "--out", str(out), "--size", "192", "--max-seconds", "4", "--quiet"]) == 0
    return out


def test_documented_outputs_and_shapes(hdtf):
    ds = load_dataset(hdtf)
    t, s = ds.n_frames, ds.size
    assert t == 100 and s == 192 and ds.manifest["format_version"] == FORMAT_VERSION
    assert set(ds.manifest["stages"]) == set(STAGE_NAMES)
    assert len(list((hdtf / "frames").glob("*.jpg"))) == t and ds.frame(t - 1).shape == (s, s, 3)
    for kind in ("person", "face", "mouth"):
        assert len(list((hdtf / "masks" / kind).glob("*.png"))) == t
        assert ds.mask(kind, 0).shape == (s, s)
    assert ds.background().shape == (s, s, 3)
    assert ds.audio().shape == (t * 640,)
    assert ds.landmarks.shape == (t, 478, 3) and ds.detected.shape == (t,)
    assert ds.head_pose.shape == (t, 4, 4)
    assert ds.neutral.shape == (478, 3) and ds.residuals.shape == (t, 478, 3)
    k = ds.basis.shape[0]
    assert ds.basis.shape == (k, 478, 3) and ds.weights.shape == (t, k) and k == 24
    assert ds.triangles.ndim == 2 and ds.triangles.shape[1] == 3 and 800 < len(ds.triangles) <= 898
    assert ds.triangles.max() < 468
    assert ds.blink.shape == (t,) and 0 <= ds.blink.min() and ds.blink.max() <= 1
    assert ds.lip_landmarks.shape == (t, 40, 2) and ds.lip_vertex_ids.shape == (40,)
    assert set(ds.lip_vertex_ids.tolist()) <= set(ds.articulation_ids.tolist())
    assert ds.features.shape == (t, 4, 81) and ds.manifest["feature"]["feature_version"] == FEATURE_VERSION
    assert ds.phone_tokens.shape == (t,) and ds.phone_tokens.max() < len(PHONES)
    assert len(ds.test_ids) == 9 and ds.test_ids[-1] == t - 1 and len(ds.train_ids) == t - 9
    for p in ("preview/preview.png", "preview/phonemes.png", "phonemes/alignment.TextGrid", "camera.json"):
        assert (hdtf / p).stat().st_size > 0


def test_face_on_every_frame_and_head_scale(hdtf):
    ds = load_dataset(hdtf)
    assert ds.detected.all()
    eye = np.linalg.norm(ds.neutral[33] - ds.neutral[263])
    assert abs(eye - 0.09) < 0.01  # metres: the nominal face size
    depth = ds.head_pose[:, 2, 3]
    assert (depth > 0.3).all() and (depth < 5).all()


def test_cameras_reproject_the_landmarks(hdtf):
    ds = load_dataset(hdtf)
    cams = ds.cameras()
    assert len(cams) == ds.n_frames and isinstance(cams[0], Camera)
    lips = ds.lip_vertex_ids
    for t in (0, ds.n_frames // 2, ds.n_frames - 1):
        cam = cams[t]
        v = ds.mesh(t)
        pc = v @ cam.rotation.T + cam.translation
        uv = np.stack([cam.fx * pc[:, 0] / pc[:, 2] + cam.cx, cam.fy * pc[:, 1] / pc[:, 2] + cam.cy], 1)
        assert np.abs(uv - ds.landmarks[t, :, :2]).max() < 0.5
        assert np.abs(uv[lips] - ds.lip_landmarks[t]).max() < 0.5
        # the compact blendshape model alone stays within a few pixels on the lips
        recon = ds.neutral + np.einsum("k,knd->nd", ds.weights[t], ds.basis)
        err = np.linalg.norm(ds.project(t, recon)[lips] - ds.lip_landmarks[t], axis=1)
        assert err.mean() < 2.0 and err.max() < 5.0


def test_phoneme_track_has_bilabials(hdtf):
    ds = load_dataset(hdtf)
    labels = {lab for _, _, lab in ds.phone_intervals}
    assert labels & set(BILABIALS)
    assert set(ds.phone_tokens.tolist()) & {phone_to_id(p) for p in BILABIALS}
    info = json.loads((hdtf / "phonemes" / "phonemes.json").read_text())["info"]
    # Whisper hears this espeak fixture poorly (confidence ~0.5) and not the same words on every machine
    # (CI once got words that did not align and fell back to Whisper's word times): every source is a phone track
    assert info["source"] in ("asr_alignment", "asr_alignment_words", "asr_words", "phone_recognition")


def test_rerun_skips_every_stage_and_force_redoes_one(hdtf, clip, capsys):
    from pdgs.trainer.prepare.config import PrepareConfig
    from pdgs.trainer.prepare.pipeline import prepare
    cfg = PrepareConfig(size=192, max_seconds=4)
    video = clip
    r = prepare(video, hdtf, cfg, progress=False, log=lambda m: None)
    assert r.skipped == list(STAGE_NAMES) and r.ran == []
    r = prepare(video, hdtf, cfg, force=["features"], progress=False, log=lambda m: None)
    assert r.ran == ["features"]
    assert (hdtf / "dataset.json").is_file()


def test_30fps_clip_comes_out_at_25fps(obama):
    ds = load_dataset(obama)
    assert ds.manifest["info"]["decode"]["source"]["fps"] == 30
    assert ds.n_frames == 75 and ds.fps == 25
    assert ds.audio().size == ds.n_frames * 640
    assert ds.detected.all()


def _run_err(argv, capsys):
    rc = main([*argv, "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    return err


def test_no_audio_is_an_error(tmp_path, capsys):
    err = _run_err([str(FACE_VIDEO_30FPS), "--out", str(tmp_path / "d")], capsys)
    assert "no audio track" in err and "--audio" in err
    assert not (tmp_path / "d" / "dataset.json").exists()


def test_unreadable_and_mismatched_inputs(tmp_path, capsys):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00" * 1000)
    assert "not a readable video" in _run_err([str(junk), "--out", str(tmp_path / "a")], capsys)
    short_audio = str(SPEECH / "peter.flac")  # 2.9 s beside a 4.4 s video
    err = _run_err([str(FACE_VIDEO_30FPS), "--audio", short_audio,
                    "--out", str(tmp_path / "b"), "--size", "64"], capsys)
    assert "differ by" in err
    assert not (tmp_path / "b" / "frames").exists() and not (tmp_path / "b" / "dataset.json").exists()


def test_no_face_names_the_frames(tmp_path, capsys):
    clip = tmp_path / "gray.mp4"
    subprocess.run([ffmpeg_exe(), "-v", "error", "-f", "lavfi", "-i", "color=gray:s=128x128:d=2:r=25",
                    "-f", "lavfi", "-i", "sine=frequency=300:duration=2:sample_rate=16000", "-shortest",
                    "-c:v", "mpeg4", str(clip)], check=True)
    err = _run_err([str(clip), "--out", str(tmp_path / "d"), "--size", "128"], capsys)
    assert "no face" in err and "frames 0-" in err
    assert not (tmp_path / "d" / "track").exists()
