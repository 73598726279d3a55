"""Fixtures of the browser tests: headless chromium with WebGPU (SwiftShader) driven by selenium, and
a static file server on a folder."""

from __future__ import annotations

import base64
import functools
import http.server
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
FLAGS = ("--headless=new", "--enable-unsafe-webgpu", "--no-sandbox", "--disable-dev-shm-usage",
         "--autoplay-policy=no-user-gesture-required")


def chromium(extra=(), webgpu: bool = True):
    """A selenium driver on headless chromium, with WebGPU (SwiftShader) or with it switched off."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    flags = FLAGS if webgpu else (*(f for f in FLAGS if f != "--enable-unsafe-webgpu"), "--disable-webgpu")
    for flag in (*flags, *extra):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def have_chromium() -> bool:
    try:
        import selenium  # noqa: F401
    except ImportError:
        return False
    return Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists() and shutil.which(CHROMIUM) is not None


needs_chromium = pytest.mark.skipif(not have_chromium(), reason="needs chromium, chromedriver and selenium")


@pytest.fixture(scope="session")
def browser():
    if not have_chromium():
        pytest.skip("needs chromium, chromedriver and selenium")
    driver = chromium()
    yield driver
    driver.quit()


class Static:
    """A static file server on `root` (python -m http.server's handler) in a thread."""

    def __init__(self, root: Path):
        handler = functools.partial(_QuietHandler, directory=str(root))
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.fixture(scope="session")
def web_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("web")
    server = Static(root)
    yield root, server.url
    server.close()


def wait_state(driver, timeout: float = 240.0) -> str:
    """The page's document.body.dataset.state once it is past `loading` (or `playing`)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        state = driver.execute_script("return document.body && document.body.dataset.state")
        if state and state not in ("loading", "playing"):
            return state
        time.sleep(0.2)
    raise AssertionError(f"the page stayed {state!r} for {timeout} s")


def page_pixels(driver, height: int, width: int) -> np.ndarray:
    """The drawn frame [H, W, 3] uint8, as the page's renderer read it back."""
    data = driver.execute_async_script("window.pdgsPage.read().then(arguments[0])")
    return np.frombuffer(base64.b64decode(data), np.uint8).reshape(height, width, 4)[..., :3]


def differences(a: np.ndarray, b: np.ndarray) -> tuple[int, float]:
    """(max 8-bit difference, % of pixels within 1 in every channel)."""
    d = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(-1)
    return int(d.max()), float(100.0 * (d <= 1).mean())
