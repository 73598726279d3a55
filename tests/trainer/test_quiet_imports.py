"""Preparation's stderr carries no stray protobuf line from importing mediapipe (and nothing
else the import writes is hidden)."""

from __future__ import annotations

import subprocess
import sys

from pdgs.trainer.prepare.quiet_imports import STRAY_LINE, without_stderr_line


def test_only_the_exact_line_is_dropped(capsys):
    with without_stderr_line(STRAY_LINE):
        print(STRAY_LINE, file=sys.stderr)
        print("a real warning", file=sys.stderr)
        print(STRAY_LINE + " (not exactly it)", file=sys.stderr)
    assert capsys.readouterr().err == f"a real warning\n{STRAY_LINE} (not exactly it)\n"


def _import_stderr(code: str) -> str:
    return subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, check=True).stderr


def test_mediapipe_import_is_quiet_after_the_preparation_package():
    # Known answer: a bare import prints the line (if mediapipe stops doing so, drop quiet_imports).
    assert STRAY_LINE in _import_stderr("import mediapipe")
    assert STRAY_LINE not in _import_stderr("import pdgs.trainer.prepare, mediapipe; mediapipe.solutions.face_mesh")
