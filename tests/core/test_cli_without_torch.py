"""A player-only install (no torch): every command's --help works, and a trainer command says in
one line what to install instead of a traceback. Each runs in a fresh interpreter in which
`import torch` fails, as it does where the trainer's extra is not installed."""

from __future__ import annotations

import pytest
from killing import python_cli, run

NO_TORCH = "sys.modules['torch'] = None  # ImportError on import, as without the package"
COMMANDS = {
    "pdgs-prepare": "pdgs.trainer.prepare.cli:main",
    "pdgs-train": "pdgs.trainer.cli:main",
    "pdgs-export": "pdgs.trainer.export_cli:main",
    "pdgs-play": "pdgs.player.cli:main",
    "pdgs-eval": "pdgs.eval.evaluate:main",
    "pdgs-serve": "pdgs.player.serve:main",
}


@pytest.mark.parametrize("prog", sorted(COMMANDS))
def test_help_works_without_torch(prog):
    out = run(python_cli(COMMANDS[prog], ["--help"], setup=NO_TORCH), timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "usage:" in out.stdout


def test_the_presets_are_all_in_the_help():
    from pdgs.trainer.config import PRESETS

    out = run(python_cli(COMMANDS["pdgs-train"], ["--help"], setup=NO_TORCH), timeout=120)
    text = " ".join(out.stdout.split())
    for name in PRESETS:
        assert f"{name}:" in text or f"{name} (default):" in text, name


@pytest.mark.parametrize("prog, args", [("pdgs-train", ["DS", "--out", "RUN"]), ("pdgs-export", ["RUN", "--out", "B"])])
def test_a_trainer_command_without_torch_says_so_in_one_line(prog, args, tmp_path):
    out = run(python_cli(COMMANDS[prog], [str(tmp_path / a) if a.isupper() else a for a in args], setup=NO_TORCH),
              timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr[-2000:]
    assert lines[0].startswith(f"{prog}: error: torch is not installed") and "[train]" in lines[0]


def test_pdgs_prepare_without_mediapipe_says_how_to_install_it(tmp_path):
    from media import FACE_VIDEO_30FPS, FACE_WAV

    setup = "sys.modules['mediapipe'] = None  # as after pip install '.[train]' alone"
    out = run(python_cli(COMMANDS["pdgs-prepare"], [str(FACE_VIDEO_30FPS), "--audio", str(FACE_WAV), "--out",
                                                    str(tmp_path / "ds"), "--max-seconds", "1", "--quiet"],
                         setup=setup), timeout=300)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr[-2000:]
    assert "mediapipe is not installed" in lines[0] and "--no-deps mediapipe==" in lines[0]
