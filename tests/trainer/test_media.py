"""What phone videos carry, on copies these tests make with ffmpeg: rotation metadata decodes
upright (and gives the same crop), variable frame rate resamples to 25 fps by the timestamps in
sync with the audio, HEVC / VP9 / ProRes decode, audio at any rate and channel layout, and a crop
past the frame's edge is filled by repeating the edge. No ../shared needed."""

import subprocess

import numpy as np
import pytest

from pdgs.features import load_audio
from pdgs.features.audio import ffmpeg_exe
from pdgs.trainer.prepare import framing, media

from media import FACE_VIDEO


def ffmpeg(*args):
    subprocess.run([ffmpeg_exe(), "-nostdin", "-v", "error", "-y", *map(str, args)], check=True)


def _frames(path, size, crop, **kw):
    return np.stack(list(media.stream_frames(path, size, crop, **kw))).astype(np.float32)


def make_portrait(out, seconds=2.0):
    """A phone-style portrait video (288x512, 25 fps, H.264 + AAC): the committed talking head at
    half size on a still, textured background, head in the upper half as when a seated person
    films themselves."""
    w, h = 288, 512
    rng = np.random.default_rng(0)
    import cv2
    bg = cv2.GaussianBlur(rng.integers(0, 255, (h, w, 3), np.uint8), (0, 0), 3)
    bg = cv2.normalize(bg, None, 0, 255, cv2.NORM_MINMAX)
    cv2.rectangle(bg, (20, 300), (120, 480), (40, 90, 160), -1)
    face = list(media.stream_frames(FACE_VIDEO, 128, (0, 0, 256), max_seconds=seconds))
    cmd = [ffmpeg_exe(), "-nostdin", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", "25", "-i", "-", "-t", f"{seconds}", "-i", str(FACE_VIDEO),
           "-map", "0:v", "-map", "1:a", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "16",
           "-c:a", "aac", "-shortest", str(out)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE)
    for f in face:
        img = bg.copy()
        img[120:248, 80:208] = f
        proc.stdin.write(img.tobytes())
    proc.stdin.close()
    assert proc.wait() == 0
    return out


@pytest.fixture(scope="module")
def portrait(tmp_path_factory):
    return make_portrait(tmp_path_factory.mktemp("portrait") / "portrait.mp4")


@pytest.mark.parametrize("transpose,degrees", [("clock", 90), ("cclock", -90)])
def test_rotation_metadata_decodes_upright_with_the_same_crop(portrait, tmp_path, transpose, degrees):
    stored = tmp_path / "stored_landscape.mp4"  # the sensor's landscape picture, as phones store it
    ffmpeg("-i", portrait, "-vf", f"transpose={transpose}", "-c:v", "libx264", "-crf", "16", "-c:a", "copy", stored)
    rotated = tmp_path / "rotated.mp4"  # + the display matrix that turns it upright (counter-clockwise)
    ffmpeg("-display_rotation", degrees, "-i", stored, "-c", "copy", rotated)
    plain, rot = media.probe(portrait), media.probe(rotated)
    assert (plain.width, plain.height, plain.rotation) == (288, 512, 0)
    assert media.probe(stored).width == 512
    assert (rot.width, rot.height, rot.rotation) == (288, 512, degrees % 360)
    box = (0, 100, 288)
    a, b = _frames(portrait, 96, box), _frames(rotated, 96, box)
    assert a.shape == b.shape
    assert np.abs(a - b).mean() < 3.0  # re-encoding noise only
    wrong = _frames(stored, 96, (0, 0, 288))  # the stored picture is not the upright one
    assert np.abs(a - wrong).mean() > 20.0
    crop_a, _, _ = framing.decide(portrait, plain, "auto", 128)
    crop_b, _, _ = framing.decide(rotated, rot, "auto", 128)
    assert crop_a.mode == crop_b.mode == "auto"
    assert np.abs(np.subtract(crop_a.box, crop_b.box)).max() <= 4


def test_auto_crop_frames_the_face_of_a_portrait_video(portrait):
    from pdgs.trainer.prepare.track import FaceTracker
    info = media.probe(portrait)
    crop, faces, warnings = framing.decide(portrait, info, "auto", 128)
    assert len(faces) == faces.n_sampled >= 4  # one sample every 12 frames
    assert abs(crop.face_share - framing.FACE_SHARE) < 0.02
    assert crop.side < 288 and crop.pad == (0, 0, 0, 0)
    assert not [w for w in warnings if "upscaled" in w or "moving" in w]
    tracker = FaceTracker()
    try:
        share = []
        for rgb in media.stream_frames(portrait, 128, crop.box, frame=(info.width, info.height)):
            lm = tracker.track(np.ascontiguousarray(rgb))
            assert lm is not None
            share.append(np.linalg.norm(lm[framing.FOREHEAD, :2] - lm[framing.CHIN, :2]) / 128)
    finally:
        tracker.close()
    share = np.asarray(share)
    assert len(share) == 50
    assert np.all(np.abs(share - framing.FACE_SHARE) < 0.06), (share.min(), share.max())
    full = framing.choose_crop("full", info.width, info.height, faces)
    assert full.side == 288 and full.face_share < 0.35  # what the old crop gave


def test_variable_frame_rate_resamples_by_timestamps_in_sync(tmp_path):
    # 60 fps frames with irregular ones dropped (gaps of 1/60 to 3/60 s), timestamps kept: a white
    # flash from 1.30 s to 1.50 s, and a tone over the same span in 44.1 kHz stereo audio
    vfr = tmp_path / "vfr.mp4"
    ffmpeg("-f", "lavfi", "-i", "color=black:s=64x64:r=60:d=3,drawbox=c=white:t=fill:enable='between(t,1.3,1.5)',"
           "select='not(eq(mod(n,5),1))*not(eq(mod(n,7),3))*not(eq(mod(n,11),4))'",
           "-f", "lavfi", "-i", "aevalsrc='if(between(t,1.3,1.5),0.5*sin(2*PI*440*t),0)':s=44100:d=3",
           "-ac", 2, "-fps_mode", "vfr", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:a", "aac", vfr)
    info = media.probe(vfr)
    frames = _frames(vfr, 32, (0, 0, 64))
    assert len(frames) == round(info.duration * 25)
    assert abs(len(frames) - 75) <= 1
    bright = np.nonzero(frames.mean(axis=(1, 2, 3)) > 128)[0]
    audio = load_audio(vfr, 16000)
    loud = np.nonzero(np.abs(audio) > 0.1)[0]
    assert abs(bright[0] - 1.3 * 25) <= 1 and abs(bright[-1] - 1.5 * 25) <= 1
    # the flash and the tone start in the same 25 fps frame (frame t owns samples 640 t ...)
    assert abs(bright[0] - loud[0] / 640) <= 1.0
    assert abs(bright[-1] - loud[-1] / 640) <= 1.0


@pytest.mark.parametrize("codec,ext", [("libx265", "mp4"), ("libvpx-vp9", "webm"), ("prores_ks", "mov")])
def test_hevc_vp9_prores_decode(tmp_path, codec, ext):
    ref = tmp_path / "ref.mp4"
    src = ["-f", "lavfi", "-i", "testsrc=size=160x120:rate=30:duration=1"]
    ffmpeg(*src, "-c:v", "libx264", "-crf", "10", "-pix_fmt", "yuv420p", ref)
    out = tmp_path / f"clip.{ext}"
    extra = {"libx265": ["-x265-params", "log-level=error", "-pix_fmt", "yuv420p"],
             "libvpx-vp9": ["-b:v", "2M", "-pix_fmt", "yuv420p"], "prores_ks": ["-pix_fmt", "yuv422p10le"]}[codec]
    ffmpeg(*src, "-c:v", codec, *extra, out)
    info = media.probe(out)
    assert (info.width, info.height) == (160, 120)
    a, b = _frames(ref, 64, (20, 0, 120)), _frames(out, 64, (20, 0, 120))
    assert len(a) == len(b) == 25
    assert np.abs(a - b).mean() < 6.0


@pytest.mark.parametrize("rate,layout", [(8000, "mono"), (48000, "5.1"), (44100, "stereo"), (22050, "quad")])
def test_audio_any_rate_and_layout(tmp_path, rate, layout):
    out = tmp_path / "a.mkv"
    ffmpeg("-f", "lavfi", "-i", "testsrc=size=64x64:rate=25:duration=2", "-f", "lavfi", "-i",
           f"sine=frequency=300:sample_rate={rate}:duration=2", "-af", f"aformat=channel_layouts={layout}",
           "-c:v", "libx264", "-c:a", "pcm_s16le", "-shortest", out)
    info = media.probe(out)
    assert info.has_audio
    audio = load_audio(out, 16000)
    assert abs(audio.size - 32000) <= 160
    assert 0.05 < np.abs(audio).max() <= 1.0


def test_crop_past_the_edge_repeats_the_edge(tmp_path):
    src = tmp_path / "src.mp4"
    ffmpeg("-f", "lavfi", "-i", "testsrc=size=160x120:rate=25:duration=0.4", "-c:v", "libx264", "-crf", "8",
           "-pix_fmt", "yuv444p", src)
    # 40 px above the frame and 20 px left of it: a 120 px square, scaled 1:1
    f = _frames(src, 120, (-20, -40, 120), frame=(160, 120))[0]
    inside = _frames(src, 120, (0, 0, 120), frame=(160, 120))[0]
    assert np.abs(f[40:, 20:] - inside[:80, :100]).mean() < 3.0
    assert np.abs(f[:40, 20:] - f[40:41, 20:]).max() < 1e-6  # rows above copy the top row
    assert np.abs(f[:, :20] - f[:, 20:21]).max() < 1e-6      # columns left copy the left column
    with pytest.raises(Exception, match="does not overlap"):
        media.crop_filter((500, 0, 100), 64, (160, 120))


def test_prepare_records_and_draws_the_crop(portrait, tmp_path):
    """pdgs-prepare on the portrait video: the auto crop in dataset.json and on preview/crop.png,
    and another --crop redoes decoding (its key) and what follows."""
    import json

    from pdgs.trainer.prepare.cli import main
    from pdgs.trainer.prepare.dataset import load_dataset
    out = tmp_path / "ds"
    assert main([str(portrait), "--out", str(out), "--size", "96", "--quiet"]) == 0
    ds = load_dataset(out)
    crop = ds.manifest["crop"]
    assert crop == ds.manifest["info"]["decode"]["crop"] and crop["mode"] == "auto"
    assert abs(crop["face_share"] - framing.FACE_SHARE) < 0.02 and crop["side"] < 288
    assert ds.manifest["config"]["crop"] == "auto" and ds.n_frames == 50
    lm = np.asarray(ds.landmarks)
    share = np.linalg.norm(lm[:, framing.FOREHEAD, :2] - lm[:, framing.CHIN, :2], axis=1) / 96
    assert np.all(np.abs(share - framing.FACE_SHARE) < 0.06)
    import cv2
    preview = cv2.imread(str(out / "preview" / "crop.png"))
    assert preview is not None and preview.shape[1] == 288  # the source is narrower than 720 px
    assert (np.abs(preview.astype(int) - [0, 255, 0]).sum(-1) < 30).sum() > 4 * crop["side"]  # the green box
    # the crop is in the decode stage's settings: another crop gives another key (stages redone)
    from types import SimpleNamespace

    from pdgs.trainer.prepare.config import PrepareConfig
    from pdgs.trainer.prepare.pipeline import STAGES
    decode = next(st for st in STAGES if st.name == "decode")
    keys = [json.dumps(decode.settings(SimpleNamespace(cfg=PrepareConfig(crop=c), digests={})), sort_keys=True)
            for c in ("auto", "full", "0,100,288")]
    assert len(set(keys)) == 3
    assert json.loads((out / "stages" / "decode.json").read_text())["info"]["crop"] == crop
