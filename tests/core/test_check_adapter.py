"""scripts/check_adapter.py, CI's guard against a run where every GPU test skips: known answers
on adapter descriptions as wgpu reports them."""

from __future__ import annotations

import importlib.util

from media import REPO

_spec = importlib.util.spec_from_file_location("check_adapter", REPO / "scripts" / "check_adapter.py")
check_adapter = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check_adapter)

LAVAPIPE = {"vendor": "llvmpipe", "device": "llvmpipe (LLVM 15.0.6, 256 bits)", "description": "Mesa 22.3.6",
            "adapter_type": "CPU", "backend_type": "Vulkan"}
GL_FALLBACK = {**LAVAPIPE, "backend_type": "OpenGL"}
RTX = {"vendor": "NVIDIA", "device": "NVIDIA GeForce RTX 4090", "description": "560.35",
       "adapter_type": "DiscreteGPU", "backend_type": "Vulkan"}


def test_expectations():
    p = check_adapter.problem
    assert p(LAVAPIPE, "lavapipe") is None and p(RTX, "gpu") is None and p(RTX, "rtx 4090") is None
    assert p(LAVAPIPE, "any") is None and p(GL_FALLBACK, "any") is None
    assert "expected lavapipe" in p(GL_FALLBACK, "lavapipe")  # llvmpipe behind OpenGL is not lavapipe
    assert "expected lavapipe" in p(RTX, "lavapipe")
    assert "expected gpu" in p(LAVAPIPE, "gpu")  # a GPU machine silently on the CPU driver fails
    assert "expected RTX 3090" in p(RTX, "RTX 3090")
    for expect in ("lavapipe", "gpu", "any"):
        assert "no GPU adapter found" in p(None, expect)


def test_default_follows_the_device_nodes(monkeypatch):
    monkeypatch.setattr(check_adapter.glob, "glob", lambda pattern: [])
    assert check_adapter.default_expectation() == "lavapipe"
    monkeypatch.setattr(check_adapter.glob, "glob", lambda pattern: [pattern] if "nvidia" in pattern else [])
    assert check_adapter.default_expectation() == "gpu"
