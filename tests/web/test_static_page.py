"""The browser player against the Python player, in real headless chromium (WebGPU on SwiftShader):
`pdgs-play --web`'s page draws the shipped obama bundle's frames, and an oracle scene, with the same
8-bit pixels as the wgpu player on lavapipe; bad input gives one readable line in the page."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import differences, page_pixels, wait_state

from pdgs.player.gpu.context import adapter_available

REPO = Path(__file__).resolve().parents[2]
OBAMA = REPO / "exported_models" / "obama"
SPEECH = REPO / "tests" / "fixtures" / "speech"

pytestmark = pytest.mark.skipif(not adapter_available(), reason="needs a GPU adapter (lavapipe) for the reference")


@pytest.fixture(scope="module")
def obama_page(web_root):
    """pdgs-play obama --audio peter.flac --transcript peter.txt --web DIR, through its main()."""
    if not (OBAMA / "bundle.json").exists():
        pytest.skip("the shipped obama bundle is not here")
    from pdgs.player.cli import main

    root, url = web_root
    assert main([str(OBAMA), "--audio", str(SPEECH / "peter.flac"), "--transcript", str(SPEECH / "peter.txt"),
                 "--web", str(root / "obama")]) == 0
    return root / "obama", f"{url}/obama/index.html"


def test_the_page_draws_pdgs_plays_frames(browser, obama_page):
    from pdgs.pixels import to_rgb8
    from pdgs.player import motion_frames
    from pdgs.player.bundle import load_bundle
    from pdgs.player.play import BundlePlayer

    folder, url = obama_page
    play = json.loads((folder / "play.json").read_text())
    assert play["frames"] > 20 and (folder / "speech.wav").stat().st_size > 0
    assert not any(folder.glob("*.wgsl"))  # the shaders come composed from the package, in shaders.json
    bundle = load_bundle(OBAMA)
    player = BundlePlayer(bundle)
    data = (folder / "motion.bin").read_bytes()
    size = play["frame_bytes"]
    h, w = bundle.camera.height, bundle.camera.width
    for n in (0, play["frames"] // 2, play["frames"] - 1):
        frame = motion_frames.decode(data[n * size:(n + 1) * size])
        assert frame.index == n
        want = to_rgb8(player.frame(frame.deform, frame.pose, frame.torso))
        browser.get(f"{url}?frame={n}")
        assert wait_state(browser) == "ready"
        assert browser.execute_script("return document.body.dataset.frame") == str(n)
        got = page_pixels(browser, h, w)
        worst, within = differences(got, want)
        print(f"obama frame {n}: max 8-bit difference {worst}, {within:.3f} % within 1")
        assert worst <= 2 and within >= 99.0
        assert float(np.abs(want.astype(int) - np.roll(want, 8, 1)).mean()) > 1  # not a blank frame
    # at 1:1 the element's screenshot is the frame
    canvas = browser.find_element("id", "view")
    assert canvas.size == {"width": w, "height": h}
    import cv2

    shot = cv2.imdecode(np.frombuffer(canvas.screenshot_as_png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert differences(shot, got)[0] <= 1


def test_an_oracle_scene_renders_as_the_python_player(browser, web_root):
    from pdgs import scenes
    from pdgs.pixels import to_rgb8
    from pdgs.player import web_assets
    from pdgs.player.gpu.renderer import GpuRenderer
    from pdgs.player.web_page import write_folder

    root, url = web_root
    cloud = scenes.synthetic_head(20000, seed=1, sh_degree=1)
    camera = scenes.head_camera(256)
    meta = {"name": "head", "width": camera.width, "height": camera.height, "num_gaussians": len(cloud),
            "sh_degree": cloud.sh_degree, "num_vertices": 0}
    write_folder(root / "head", meta, web_assets.scene_arrays(cloud, camera), [], 25.0)
    renderer = GpuRenderer()
    renderer.set_scene(cloud)
    want = to_rgb8(np.clip(renderer.render(camera).image, 0.0, 1.0))
    browser.get(f"{url}/head/index.html?frame=0")
    assert wait_state(browser) == "ready"
    worst, within = differences(page_pixels(browser, 256, 256), want)
    print(f"synthetic head: max 8-bit difference {worst}, {within:.3f} % within 1")
    assert worst <= 2 and within >= 99.0


def test_a_page_that_cannot_load_its_avatar_says_why(browser, obama_page, web_root):
    folder, _ = obama_page
    root, url = web_root
    missing = root / "missing"
    shutil.copytree(folder, missing)
    (missing / "avatar.bin").unlink()
    browser.get(f"{url}/missing/index.html?frame=0")
    assert wait_state(browser) == "error: cannot load the avatar: avatar.bin is missing " \
        f"(HTTP 404 for {url}/missing/avatar.bin)"
    other = root / "other"
    shutil.copytree(folder, other)
    doc = json.loads((other / "avatar.json").read_text())
    doc["version"] = 1  # an avatar of before: its binding records are another size
    (other / "avatar.json").write_text(json.dumps(doc))
    browser.get(f"{url}/other/index.html?frame=0")
    assert "has format version 1; this page reads version 2" in wait_state(browser)
    browser.get(f"{url}/obama/index.html?frame=100000")
    assert wait_state(browser).startswith("error: ?frame=100000: this utterance has ")


def test_the_page_plays_in_step_with_its_audio(browser, obama_page):
    _, url = obama_page
    browser.get(f"{url}?autoplay=1")
    assert wait_state(browser) == "ended"
    stats = browser.execute_script("return window.pdgsPage.stats")
    assert stats["shown"] > 0
    # each frame drawn is the one the audio clock says as its render begins: when it appears the clock
    # is at most its render time further (+1 for the frame boundary), never behind by more (no lag
    # builds up), and the last frames drawn are the utterance's last
    lag, ms = np.array(stats["lag_frames"]), np.array(stats["render_ms"])
    print(f"played: {stats['shown']} frames drawn of {stats['frames']}, render p50 {np.median(ms):.0f} ms, "
          f"clock minus drawn p50 {np.median(lag)} max {lag.max()} frames")
    assert np.all(lag >= 0) and np.all(lag <= np.ceil(ms / 40.0) + 1)
    assert stats["targets"] == sorted(stats["targets"])
    assert stats["targets"][-1] >= stats["frames"] - 2 - int(np.ceil(ms.max() / 40.0))
