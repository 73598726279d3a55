"""`pdgs-play BUNDLE --out x.mp4` killed with SIGKILL while it encodes leaves no x.mp4 and nothing
that plays: ffmpeg dies with the player (it would otherwise finish a valid video from the frames it
got), and its temporary file is named .x.mp4.XXXXXXXX.partial; the next run removes it."""

from __future__ import annotations

import random
import subprocess
import time

import killing
from killing import kill_when, leftovers, python_cli, run

from media import SPEECH


def test_play_killed_while_encoding_leaves_no_video(tiny_bundle, tmp_path):
    import imageio_ffmpeg

    _, bundle = tiny_bundle
    speech = SPEECH / "mother"
    out = tmp_path / "x.mp4"
    cmd = python_cli("pdgs.player.cli:main", [str(bundle), "--audio", str(speech.with_suffix(".flac")),
                                              "--transcript", str(speech.with_suffix(".txt")), "--out", str(out)])

    def encoding() -> bool:
        return any(p.stat().st_size > 0 for p in tmp_path.glob(".x.mp4.*.partial"))

    code = kill_when(cmd, encoding, delay=random.Random(14).uniform(0.0, 0.3))
    assert code is None, f"pdgs-play ended before it could be killed: {killing.last_stderr}"
    assert not out.exists()
    partial = list(tmp_path.glob(".x.mp4.*.partial"))
    assert [p.name for p in tmp_path.iterdir()] == [p.name for p in partial]  # nothing else was written
    size = partial[0].stat().st_size
    time.sleep(1.0)
    assert partial[0].stat().st_size == size  # ffmpeg is gone, not finishing the file
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(partial[0]), "-f", "null",
                            "-"], capture_output=True, text=True)
    assert probe.returncode != 0  # not a playable video (no moov atom)

    done = run(cmd)
    assert done.returncode == 0, done.stderr[-2000:]
    assert out.is_file() and leftovers(tmp_path) == []
