"""Pictures for a person to check a prepared dataset: mesh and landmarks over a frame, the masks,
the background plate; and the phoneme track under the audio waveform."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdgs.atomic import atomic_path
from pdgs.timebase import FPS


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def preview_image(root: Path, out: Path) -> None:
    from matplotlib.collections import LineCollection

    from pdgs.trainer.prepare.dataset import Dataset
    plt = _plt()
    ds = Dataset.__new__(Dataset)  # the manifest is written last: read the parts directly
    ds.root = Path(root)
    import json
    intr = json.loads((ds.root / "camera.json").read_text())
    ds.size, ds.fx, ds.fy, ds.cx, ds.cy = intr["width"], intr["fx"], intr["fy"], intr["cx"], intr["cy"]
    n = len(ds.head_pose)
    t = int(np.argmax(np.asarray(ds.lip_landmarks)[:, :, 1].std(1)))  # a frame with the mouth open
    frame = ds.frame(t)
    pts = ds.project(t)
    tris = np.asarray(ds.triangles)
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.4), dpi=100)
    ax = axes[0]
    ax.imshow(frame)
    ax.add_collection(LineCollection(pts[edges], colors="lime", linewidths=0.3, alpha=0.7))
    lips = np.asarray(ds.lip_landmarks[t])
    ax.scatter(lips[:, 0], lips[:, 1], s=6, c="red", label="lip landmarks")
    art = np.asarray(ds.articulation_ids)
    ax.scatter(pts[art, 0], pts[art, 1], s=1.5, c="yellow", label="articulation vertices")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title(f"frame {t}: proxy mesh + lip landmarks")
    over = frame.astype(np.float32) / 255.0 * 0.5
    for kind, ch in (("person", 2), ("face", 1), ("mouth", 0)):
        over[..., ch] += 0.5 * ds.mask(kind, t) / 255.0
    axes[1].imshow(np.clip(over, 0, 1))
    axes[1].set_title("masks: person (blue) face (green) mouth (red)")
    axes[2].imshow(ds.background())
    axes[2].set_title("background plate")
    blink = np.asarray(ds.blink)
    axes[3].plot(np.arange(n) / FPS, blink, label="blink")
    w = np.asarray(ds.weights)
    axes[3].plot(np.arange(n) / FPS, w[:, 0] / (np.abs(w[:, 0]).max() + 1e-9), label="expression w0", lw=0.8)
    axes[3].set_xlabel("s")
    axes[3].legend(fontsize=7)
    axes[3].set_title("blink and first expression weight")
    for a in axes[:3]:
        a.set_axis_off()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as p:
        fig.savefig(p, format="png")
    plt.close(fig)


def phoneme_plot(root: Path, out: Path, max_seconds: float = 10.0) -> None:
    import json

    import soundfile
    plt = _plt()
    audio, sr = soundfile.read(str(Path(root) / "audio.wav"), dtype="float32")
    d = json.loads((Path(root) / "phonemes" / "phonemes.json").read_text())
    dur = min(len(audio) / sr, max_seconds)
    a = audio[: int(dur * sr)]
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(16, 4), dpi=100, sharex=True,
                                   gridspec_kw={"height_ratios": [2, 1]})
    ax0.plot(np.arange(a.size) / sr, a, lw=0.3, color="k")
    ax0.set_title(f"audio and phonemes (source: {d['info']['source']}); first {dur:.1f} s")
    for s, e, lab in d["intervals"]:
        if s >= dur:
            break
        silent = lab in ("SIL", "SP")
        color = "0.85" if silent else ("tab:red" if lab in ("P", "B", "M") else "tab:blue")
        ax1.axvspan(s, min(e, dur), color=color, alpha=0.35 if not silent else 0.5, lw=0)
        ax1.axvline(s, color="0.5", lw=0.3)
        if not silent:
            ax1.text((s + min(e, dur)) / 2, 0.5, lab, ha="center", va="center", fontsize=6, rotation=90)
    for s, e, w in d["info"].get("words", []):
        if s < dur:
            ax0.text((s + e) / 2, ax0.get_ylim()[1] * 0.85, w, ha="center", fontsize=7, color="tab:green")
    ax1.set_yticks([])
    ax1.set_xlim(0, dur)
    ax1.set_xlabel("seconds (bilabials P B M in red)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as p:
        fig.savefig(p, format="png")
    plt.close(fig)
