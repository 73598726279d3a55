"""Training speed of the quick preset: the original schedule (baseline) against the speed settings
(SpeedConfig) of the presets quick (exact: shape buckets, compiled intersection) and quick-fast
(also the coarse early Stage 1 and the Stage 2 face region), in one run.

    .venv/bin/python benchmarks/train.py /tmp/obama_ds [--steps 200] [--warmup 10] [--block 10] [--threads N]
        [--variants baseline quick quick-fast quick-1thread quick-eager]

quick-1thread is the quick preset with `speed.threads=1` (torch's intra-op pool of one thread), the
others at torch's default (the cores); quick-eager is the quick preset without torch.compile
(`--no-compile`).

Each variant runs in a process of its own with an empty inductor cache (both compile from cold) on
the dataset at the quick preset's settings; they take turns, a block of steps each, so that a
change of the machine's load falls on both. Each is timed at four points of the schedule:
  s1_start   Stage 1 at its first steps (the seeded Gaussians; coarse size where the variant has it)
  s1_coarse  Stage 1 at the Gaussian budget, still in the coarse steps (variants with them)
  s1_full    Stage 1 at the budget at full size
  s2         Stage 2 at the budget (the motion generator; the face region where the variant has it)
The avatar is grown to the budget by one densification with a zero gradient threshold. A step
in which torch.compile made a graph counts as compile time: its excess over the median step of
its phase. One preview and one checkpoint are timed too.

The projection of the whole preset assumes the Gaussian count of a real run: the seeded count
until densification starts, then linear up to the budget by step 1000, the budget after; a step
takes the time interpolated in the Gaussian count between the measured points of its phase.
Times on a shared CPU are inflated and noisy: compare the variants by the ratios of one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

VARIANTS = ("baseline", "quick", "quick-fast")  # baseline: the quick preset's original schedule
# more, by --variants: the quick preset at one torch thread (speed.threads=1), the others at torch's
# default; the quick preset without torch.compile
EXTRA_VARIANTS = ("quick-1thread", "quick-eager")
PRESET_PREVIEW_EVERY = PRESET_CHECKPOINT_EVERY = 250  # the quick preset's, read in _config
RAMP_END = 1000  # the step by which a real quick run reaches its Gaussian budget (assumed)


def _config(variant: str):
    """A preset ("quick", "quick-fast") or the quick preset's original schedule ("baseline"); no previews or checkpoints
    inside the timed phases (they are timed on their own)."""
    from pdgs.trainer.config import PRESETS, SpeedConfig

    cfg = PRESETS["quick" if variant in ("baseline", *EXTRA_VARIANTS) else variant]
    global PRESET_PREVIEW_EVERY, PRESET_CHECKPOINT_EVERY
    PRESET_PREVIEW_EVERY, PRESET_CHECKPOINT_EVERY = cfg.preview_every, cfg.checkpoint_every
    if variant == "baseline":
        cfg = dataclasses.replace(cfg, speed=SpeedConfig())
    elif variant == "quick-1thread":
        cfg = dataclasses.replace(cfg, speed=dataclasses.replace(cfg.speed, threads=1))
    elif variant == "quick-eager":
        cfg = dataclasses.replace(cfg, compile=False)
    return dataclasses.replace(cfg, preview_every=10**9, checkpoint_every=10**9)


def _graphs() -> int:
    from torch._dynamo.utils import counters

    return sum(counters["stats"].values()) + sum(counters["frames"].values())


def _timed(tr, n: int) -> tuple[list[float], float]:
    """n train steps -> (seconds of the steps that compiled nothing, seconds lost to compiling)."""
    plain, compiled = [], []
    for _ in range(n):
        before = _graphs()
        t0 = time.perf_counter()
        tr.train_step()
        dt = time.perf_counter() - t0
        (compiled if _graphs() != before else plain).append(dt)
    median = statistics.median(plain) if plain else 0.0
    return plain, sum(max(0.0, c - median) for c in compiled)


class Worker:
    """One variant's trainer, driven phase by phase (see main)."""

    def __init__(self, variant: str, dataset: str):
        import torch

        from pdgs.trainer.train import Trainer

        self.cfg = cfg = _config(variant)
        self.tr = Trainer(dataset, tempfile.mkdtemp(prefix=f"pdgs-bench-{variant}-"), cfg, progress=False)
        self.off = dataclasses.replace(cfg.densify, start=10**9)  # no densification while timing
        self.tr.densifier.cfg = self.off
        self.res = {"variant": variant, "threads": torch.get_num_threads(), "n0": len(self.tr.avatar),
                    "speed": dataclasses.asdict(cfg.speed), "phases": {}, "compile_s": 0.0,
                    "cfg": {"canonical": cfg.canonical_steps, "joint": cfg.joint_steps,
                            "coarse": cfg.speed.coarse_steps, "densify_start": cfg.densify.start,
                            "budget": cfg.densify.budget, "previews": cfg.total_steps // PRESET_PREVIEW_EVERY,
                            "checkpoints": cfg.total_steps // PRESET_CHECKPOINT_EVERY}}
        self.times: dict[str, list[float]] = {}

    def phase_step(self, name: str) -> int:
        c = self.cfg
        coarse = c.speed.coarse_steps
        return {"s1_start": 0, "s1_coarse": min(coarse, c.canonical_steps) // 2,
                "s1_full": max(coarse, c.canonical_steps // 2), "s2": c.canonical_steps}[name]

    def block(self, name: str, steps: int, timed: bool) -> None:
        """`steps` steps at the phase's point of the schedule (timed or a warm-up)."""
        if name == "s1_coarse" and self.cfg.speed.coarse_steps == 0:
            return
        self.tr.step = self.phase_step(name) + len(self.times.get(name, []))
        plain, lost = _timed(self.tr, steps)
        self.res["compile_s"] += lost
        if timed:
            self.times.setdefault(name, []).extend(plain)
            t = self.times[name]
            self.res["phases"][name] = {"step_s": statistics.median(t), "mean_s": statistics.fmean(t),
                                        "n": len(self.tr.avatar), "steps": len(t)}

    def grow(self) -> None:
        """To the budget: one densification with every Gaussian a candidate."""
        tr = self.tr
        tr.densifier.cfg = dataclasses.replace(self.off, start=0, interval=1, grad_threshold=0.0)
        tr.train_step()
        tr.densifier.maybe_step(1, tr.avatar, tr.gopt)
        tr.densifier.cfg = self.off

    def extras(self) -> None:
        t = time.perf_counter()
        self.tr.preview()  # the first compiles the kernels without gradients: compile time
        first = time.perf_counter() - t
        t = time.perf_counter()
        self.tr.preview()
        self.res["preview_s"] = time.perf_counter() - t
        self.res["compile_s"] += max(0.0, first - self.res["preview_s"])
        t = time.perf_counter()
        self.tr.save()
        self.res["checkpoint_s"] = time.perf_counter() - t


def serve(variant: str, dataset: str) -> None:
    """The worker process: one JSON command per stdin line, one JSON answer per stdout line."""
    w = Worker(variant, dataset)
    out = sys.stdout
    sys.stdout = sys.stderr  # nothing else may write to the answer stream
    print(json.dumps({"ready": True}), file=out, flush=True)
    for line in sys.stdin:
        cmd = json.loads(line)
        if cmd["cmd"] == "block":
            w.block(cmd["phase"], cmd["steps"], cmd["timed"])
        elif cmd["cmd"] == "grow":
            w.grow()
        elif cmd["cmd"] == "extras":
            w.extras()
        elif cmd["cmd"] == "result":
            print(json.dumps(w.res), file=out, flush=True)
            return
        print(json.dumps({"ok": True}), file=out, flush=True)


def project(r: dict) -> dict:
    """Seconds of the whole preset by part, from one worker's measurements."""
    c, ph = r["cfg"], r["phases"]
    n0, nb = r["n0"], ph["s1_full"]["n"]

    def count(step: int) -> float:
        if step < c["densify_start"]:
            return n0
        return min(nb, n0 + (nb - n0) * (step - c["densify_start"]) / max(1, RAMP_END - c["densify_start"]))

    def interp(lo: dict, hi: dict, n: float) -> float:
        f = (n - lo["n"]) / max(1, hi["n"] - lo["n"])
        return lo["step_s"] + f * (hi["step_s"] - lo["step_s"])

    s1 = 0.0
    for step in range(c["canonical"]):
        if step < c["coarse"]:
            s1 += interp(ph["s1_start"], ph["s1_coarse"], count(step))
        elif c["coarse"] > 0:  # full size: the start point was measured at the coarse size
            s1 += ph["s1_full"]["step_s"] * (count(step) / nb) if count(step) < nb else ph["s1_full"]["step_s"]
        else:
            s1 += interp(ph["s1_start"], ph["s1_full"], count(step))
    s2 = c["joint"] * ph["s2"]["step_s"]
    other = c["previews"] * r["preview_s"] + c["checkpoints"] * r["checkpoint_s"]
    return {"stage1_s": s1, "stage2_s": s2, "compile_s": r["compile_s"], "previews_checkpoints_s": other,
            "total_s": s1 + s2 + r["compile_s"] + other}


class Remote:
    """A worker process of one variant with its own empty inductor cache (a cold compile)."""

    def __init__(self, variant: str, args):
        env = dict(os.environ)
        self.cache = tempfile.TemporaryDirectory(prefix="pdgs-inductor-")
        env["TORCHINDUCTOR_CACHE_DIR"] = self.cache.name
        if args.threads:
            env["OMP_NUM_THREADS"] = str(args.threads)
        cmd = [sys.executable, "-P", os.path.abspath(__file__), args.dataset, "--worker", variant]
        self.variant = variant
        self.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.call(None)

    def call(self, cmd: dict | None) -> dict:
        if cmd is not None:
            self.proc.stdin.write(json.dumps(cmd) + "\n")
            self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            sys.exit(f"benchmarks/train.py: the {self.variant} worker failed (its stderr is above)")
        return json.loads(line)

    def close(self) -> dict:
        res = self.call({"cmd": "result"})
        self.proc.wait()
        self.cache.cleanup()
        return res


def measure(args) -> dict:
    """Both variants, alternating blocks of steps so that a change of the machine's load hits both."""
    workers = {v: Remote(v, args) for v in args.variants}
    blocks = max(1, args.steps // args.block)
    for name in ("s1_start", "grow", "s1_coarse", "s1_full", "s2", "extras"):
        print(f"  {name} ...", file=sys.stderr, flush=True)
        if name in ("grow", "extras"):
            for w in workers.values():
                w.call({"cmd": name})
            continue
        for w in workers.values():
            w.call({"cmd": "block", "phase": name, "steps": args.warmup, "timed": False})
        for _ in range(blocks):
            for w in workers.values():
                w.call({"cmd": "block", "phase": name, "steps": args.block, "timed": True})
    return {v: w.close() for v, w in workers.items()}


def blocks_of(args) -> int:
    return max(1, args.steps // args.block) * args.block


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--steps", type=int, default=200, help="timed steps per phase (after the warm-up)")
    ap.add_argument("--warmup", type=int, default=10, help="untimed steps before each phase")
    ap.add_argument("--block", type=int, default=10, help="steps per turn: the variants alternate blocks")
    ap.add_argument("--threads", type=int, default=0, help="OMP_NUM_THREADS for both (0: torch's default)")
    ap.add_argument("--variants", nargs="+", choices=VARIANTS + EXTRA_VARIANTS, default=list(VARIANTS),
                    help="the variants to time (baseline first: the others are compared with it)")
    ap.add_argument("--worker", choices=VARIANTS + EXTRA_VARIANTS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not args.worker and args.variants[0] != "baseline":
        sys.exit("benchmarks/train.py: --variants must start with baseline (the others are compared with it)")
    if args.worker:
        serve(args.worker, args.dataset)
        return
    results = measure(args)
    base = results["baseline"]
    others = [v for v in args.variants if v != "baseline"]
    print(f"\n## Training steps, quick preset on {args.dataset} ({base['threads']} threads, "
          f"{blocks_of(args)} timed steps per phase after {args.warmup}, in alternating blocks of {args.block})\n")
    print("seconds per step (steps per second); speed-up over the baseline\n")
    print("| phase | Gaussians | baseline | " + " | ".join(others) + " |")
    print("|---|---|---|" + "---|" * len(others))
    for name in ("s1_start", "s1_coarse", "s1_full", "s2"):
        a = base["phases"].get(name, base["phases"]["s1_full"] if name == "s1_coarse" else None)
        cells = []
        for v in others:
            b = results[v]["phases"].get(name, results[v]["phases"]["s1_full"] if name == "s1_coarse" else None)
            cells.append(f"{b['step_s']:.3f} ({1 / b['step_s']:.2f}) {a['step_s'] / b['step_s']:.2f}x")
        print(f"| {name} | {a['n']} | {a['step_s']:.3f} ({1 / a['step_s']:.2f}) | " + " | ".join(cells) + " |")
    proj = {v: project(results[v]) for v in args.variants}
    print("\n## Projected wall time of the whole preset, seconds (speed-up over the baseline)\n")
    print("| part | baseline | " + " | ".join(others) + " |")
    print("|---|---|" + "---|" * len(others))
    for k in ("stage1_s", "stage2_s", "compile_s", "previews_checkpoints_s", "total_s"):
        pa = proj["baseline"][k]
        cells = [f"{proj[v][k]:.0f} ({pa / proj[v][k]:.2f}x)" if proj[v][k] >= 0.5 else "0" for v in others]
        print(f"| {k[:-2]} | {pa:.0f} | " + " | ".join(cells) + " |")
    print("\nCompile time: the first compile and every recompile inside the timed phases.")

if __name__ == "__main__":
    main()
