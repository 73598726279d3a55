"""Every command line runs through pdgs.errors.exit_code_of: an OSError (a full disk, a folder
that cannot be written) or a PdgsError ends in one `prog: error: ...` line and exit 2, Ctrl-C in
one line and 130, through each real main()."""

from __future__ import annotations

import errno
import importlib
import subprocess

import pytest

from pdgs.errors import PdgsError, error_line, exit_code_of


def _disk_full(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device", "/data/out/frames")


def _interrupted(*args, **kwargs):
    raise KeyboardInterrupt


# prog, module of main(), what to replace by the failure (module, attribute), argv
COMMANDS = [
    ("pdgs-prepare", "pdgs.trainer.prepare.cli", ("pdgs.trainer.prepare.pipeline", "prepare"),
     ["talk.mp4", "--out", "ds"]),
    ("pdgs-train", "pdgs.trainer.cli", ("pdgs.trainer.train", "Trainer"), ["ds", "--out", "run"]),
    ("pdgs-export", "pdgs.trainer.export_cli", ("pdgs.trainer.export", "export_bundle"), ["run", "--out", "b"]),
    ("pdgs-eval", "pdgs.eval.evaluate", ("pdgs.eval.evaluate", "evaluate"), ["run", "ds", "--out", "r"]),
    ("pdgs-play", "pdgs.player.cli", ("pdgs.player.play", "play"),
     ["bundle", "--audio", "s.wav", "--out", "x.mp4"]),
]


@pytest.mark.parametrize("prog, module, target, argv", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_oserror_is_one_line_and_exit_2(prog, module, target, argv, monkeypatch, capsys):
    monkeypatch.setattr(importlib.import_module(target[0]), target[1], _disk_full)
    assert importlib.import_module(module).main(argv) == 2
    err = capsys.readouterr().err  # (pdgs-eval says what it measures first)
    assert err.endswith(f"\n{prog}: error: /data/out/frames: No space left on device\n") or \
        err == f"{prog}: error: /data/out/frames: No space left on device\n"
    assert "Traceback" not in err


@pytest.mark.parametrize("prog, module, target, argv", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_interrupt_is_one_line_and_exit_130(prog, module, target, argv, monkeypatch, capsys):
    monkeypatch.setattr(importlib.import_module(target[0]), target[1], _interrupted)
    assert importlib.import_module(module).main(argv) == 130
    last = capsys.readouterr().err.splitlines()[-1]
    assert last.startswith(f"{prog}: interrupted")


def test_wrapper_known_answers(capsys):
    assert exit_code_of("p", lambda: None) == 0
    assert exit_code_of("p", lambda: 3) == 3
    assert exit_code_of("p", lambda: (_ for _ in ()).throw(PdgsError("bad input"))) == 2
    assert capsys.readouterr().err == "p: error: bad input\n"
    with pytest.raises(ZeroDivisionError):  # a bug keeps its traceback
        exit_code_of("p", lambda: 1 / 0)
    assert error_line(FileNotFoundError(errno.ENOENT, "No such file or directory", "a.wav")) == \
        "a.wav: No such file or directory"
    assert error_line(OSError("plain")) == "plain"
    assert error_line(MemoryError()) == "out of memory"
    assert error_line(subprocess.CalledProcessError(1, ["ffmpeg", "-i"])) == "ffmpeg failed with exit status 1"


@pytest.mark.parametrize("argv, says", [
    (["--lookahead", "0"], "--lookahead must be at least 1 frame"),
    (["--phoneme-lookahead", "2"], "--phoneme-lookahead P needs --lookahead L"),
    (["--lookahead", "4", "--phoneme-lookahead", "5"], "1 <= P <= L"),
])
def test_train_refuses_bad_lookaheads_before_any_work(argv, says, monkeypatch, capsys):
    monkeypatch.setattr(importlib.import_module("pdgs.trainer.train"), "Trainer", _disk_full)  # never reached
    assert importlib.import_module("pdgs.trainer.cli").main(["ds", "--out", "run", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pdgs-train: error: ") and says in err[0], err
