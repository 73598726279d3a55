"""pdgs-serve on Ray Serve (pdgs.scale.serve_app), 2 replicas of one server-rendered session each, on a
local Ray in a loopback-only namespace: two clients at once are both served, by different replicas;
a replica killed mid-session cuts off only that session (closed without its stats); a new client
is then served."""

from __future__ import annotations

import json
from pathlib import Path

from ray_env import need_ray_on_loopback, run_on_loopback

from media import SPEECH

HERE = Path(__file__).resolve().parent
FRAMES = 73  # peter.flac: 2.9 s at 25 fps


def test_two_replicas_serve_beyond_one_and_survive_a_killed_one(tiny_bundle, tmp_path):
    need_ray_on_loopback()
    _, bundle = tiny_bundle
    result = tmp_path / "serve.json"
    res = run_on_loopback([str(HERE / "serve_scenario.py"), str(bundle), str(SPEECH / "peter.flac"), str(result)],
                          timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    out = json.loads(result.read_text())
    a, b = out["together"]
    for c in (a, b):
        assert c["texts"][0] == "ready" and c["texts"][-1] == "stats", c["texts"]
        assert c["frames"] >= FRAMES and not c["closed_without_stats"]
    assert a["replica"] and b["replica"] and a["replica"] != b["replica"]  # the second went to the other replica
    cut = out["cut_off"]
    assert cut["texts"][0] == "ready" and cut["closed_without_stats"] and 5 <= cut["frames"] < FRAMES
    assert cut["replica"].endswith(":" + out["killed_replica"])
    after = out["after"]
    assert after["texts"][-1] == "stats" and after["frames"] >= FRAMES
    assert after["replica"] != cut["replica"]
