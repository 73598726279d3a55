"""What each batch item runs and where it writes: the command line of its pdgs command, its output
path under the batch's folder, and the fingerprint that tells a finished item from a changed one."""

from __future__ import annotations

import hashlib
import json
import os
from importlib.metadata import entry_points
from pathlib import Path

from pdgs.errors import PdgsError
from pdgs.scale.manifest import Item, Manifest

COMMANDS = {"prepare": "pdgs-prepare", "train": "pdgs-train", "export": "pdgs-export", "play": "pdgs-play",
            "eval": "pdgs-eval"}
STATE_DIR = ".pdgs-batch"  # under --out: done and started records, locks, logs (docs/scale.md)
SUMMARY = "batch-summary.json"


def output_path(out: Path, item: Item) -> Path:
    """The item's output: a folder OUT/ID (dataset, run, bundle, report), or OUT/ID.mp4 for play."""
    return out / (f"{item.id}.mp4" if item.kind == "play" else item.id)


def entry_point(command: str) -> str:
    """'pdgs-train' -> 'pdgs.trainer.cli:main', from the installed package's console scripts."""
    found = entry_points(group="console_scripts", name=command)
    if not found:
        raise PdgsError(f"{command} is not installed (pip install pdgs)")
    return next(iter(found)).value


def command_args(manifest: Manifest, item: Item, out: Path) -> list[str]:
    """The item's arguments for its pdgs command (without --resume, which the runner adds)."""
    def src(key: str) -> str:
        value = item.inputs[key]
        return str(output_path(out, manifest.items[value])) if value in manifest.items else value

    def opt(*keys: str) -> list[str]:
        return [a for k in keys if k in item.inputs for a in (f"--{k}", src(k))]

    dest = str(output_path(out, item))
    if item.kind == "prepare":
        head = [src("video"), *opt("audio", "transcript", "textgrid")]
    elif item.kind == "train":
        head = [src("dataset")]
    elif item.kind == "export":
        head = [src("run")]
    elif item.kind == "play":
        head = [src("bundle"), *opt("audio", "transcript", "textgrid")]
    else:
        head = [src("target"), src("dataset")]
    return [*head, "--out", dest, *item.args]


def _stat_digest(path: Path) -> list:
    """Size and modification time of a file, or of every file under a folder: cheap, and changes
    when the input is rewritten (a content hash of a long video on shared storage would not be)."""
    if path.is_file():
        st = path.stat()
        return [st.st_size, st.st_mtime_ns]
    rows = []
    for root, dirs, files in os.walk(path):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(files):
            if not name.startswith("."):
                p = Path(root, name)
                st = p.stat()
                rows.append([str(p.relative_to(path)), st.st_size, st.st_mtime_ns])
    return rows


def fingerprints(manifest: Manifest, out: Path) -> dict[str, str]:
    """id -> sha256 of what the item is: its command, its path inputs' sizes and times, and its
    dependencies' fingerprints (so a changed upstream item re-runs everything below it)."""
    fps: dict[str, str] = {}
    for i in manifest.order():
        item = manifest.items[i]
        doc = {"kind": item.kind, "args": command_args(manifest, item, out),
               "inputs": {k: (fps[v] if v in manifest.items else _stat_digest(Path(v)))
                          for k, v in sorted(item.inputs.items())},
               "after": {d: fps[d] for d in item.deps}}
        fps[i] = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
    return fps


def state_path(out: Path, item_id: str, what: str) -> Path:
    """OUT/.pdgs-batch/ID.done.json, ID.started.json, ID.lock, ID.log."""
    return out / STATE_DIR / f"{item_id}.{what}"


def read_record(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def finished(out: Path, item: Item, fingerprint: str) -> dict | None:
    """The item's done record when it finished with this fingerprint and its output is still there."""
    rec = read_record(state_path(out, item.id, "done.json"))
    if rec and rec.get("fingerprint") == fingerprint and output_path(out, item).exists():
        return rec
    return None
