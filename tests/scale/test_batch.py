"""pdgs-batch on a local Ray (one CPU): an item that works, one whose command fails (its own error
line in the table and the summary), one blocked behind it; a re-run skips what finished."""

from __future__ import annotations

import json

from ray_env import batch, need_ray_on_loopback

from media import SPEECH


def _frames(mp4) -> int:
    import imageio_ffmpeg

    return imageio_ffmpeg.count_frames_and_secs(str(mp4))[0]


def test_batch_runs_reports_failures_and_skips_finished_items(tiny_bundle, tmp_path):
    need_ray_on_loopback()
    _, bundle = tiny_bundle
    empty = tmp_path / "not_a_bundle"
    empty.mkdir()
    manifest = tmp_path / "m.toml"
    manifest.write_text(f"""version = 1
[[play]]
id = "peter"
bundle = "{bundle}"
audio = "{SPEECH / 'peter.flac'}"
transcript = "{SPEECH / 'peter.txt'}"
args = ["--quiet"]

[[play]]
id = "broken"
bundle = "not_a_bundle"
audio = "{SPEECH / 'peter.flac'}"
args = ["--quiet"]

[[play]]
id = "later"
bundle = "{bundle}"
audio = "{SPEECH / 'peter.flac'}"
after = ["broken"]
""")
    out = tmp_path / "out"
    res = batch([str(manifest), "--out", str(out), "--num-cpus", "1"])
    assert res.returncode == 1, res.stderr[-3000:]
    summary = json.loads((out / "batch-summary.json").read_text())
    states = {it["id"]: it for it in summary["items"]}
    assert states["peter"]["state"] == "done" and states["peter"]["attempt"] == 1
    assert states["broken"]["state"] == "failed"
    assert states["broken"]["error"].startswith("pdgs-play: error: ")  # the command's own line
    assert states["later"]["state"] == "blocked" and states["later"]["error"] == "needs broken, which failed"
    assert summary["counts"]["done"] == 1 and summary["counts"]["failed"] == 1
    assert "[1/3 done, 0 running, 1 failed, 1 blocked] later: blocked" in res.stderr
    table = res.stdout.splitlines()
    assert table[0].split()[:3] == ["item", "kind", "state"]
    assert any(r.split()[:3] == ["broken", "play", "failed"] and "pdgs-play: error:" in r for r in table)
    assert _frames(out / "peter.mp4") == 73  # 2.9 s at 25 fps
    assert not (out / "broken.mp4").exists() and not (out / "later.mp4").exists()
    assert sorted(p.name for p in out.iterdir()) == [".pdgs-batch", "batch-summary.json", "peter.mp4"]

    mtime = (out / "peter.mp4").stat().st_mtime_ns
    again = batch([str(manifest), "--out", str(out), "--num-cpus", "1"])
    assert again.returncode == 1
    states = {it["id"]: it for it in json.loads((out / "batch-summary.json").read_text())["items"]}
    assert states["peter"]["state"] == "skipped" and (out / "peter.mp4").stat().st_mtime_ns == mtime
    assert states["broken"]["state"] == "failed"  # tried again: a failure is not a finished item
    assert (out / ".pdgs-batch" / "peter.log").read_text().count("--- attempt") == 1


def test_bad_address_is_one_line(tmp_path):
    need_ray_on_loopback()
    from ray_env import run_on_loopback

    manifest = tmp_path / "m.toml"
    (tmp_path / "a.wav").write_bytes(b"")
    manifest.write_text('version = 1\n[[play]]\nid = "x"\nbundle = "."\naudio = "a.wav"\n')
    from pdgs.scale.local_cluster import free_port

    res = run_on_loopback(["-c", "import sys\nfrom pdgs.scale.batch import main\nsys.exit(main(sys.argv[1:]))",
                           str(manifest), "--out", str(tmp_path / "o"), "--address", f"127.0.0.1:{free_port()}"],
                          timeout=300)
    assert res.returncode == 2, res.stderr[-2000:]
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("pdgs-batch: error: cannot connect to the Ray cluster at 127.0.0.1:"), res.stderr[-2000:]


