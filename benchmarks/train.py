"""Training speed of the quick preset: the original schedule (baseline) against the speed settings
(SpeedConfig: shape buckets, coarse early Stage 1, Stage 2 face region), in one run.

    .venv/bin/python benchmarks/train.py /tmp/obama_ds [--steps 200] [--warmup 10] [--threads N]

Each variant runs in a fresh process with an empty inductor cache (both compile from cold) on the
dataset at the quick preset's settings, and is timed at four points of the schedule:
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

VARIANTS = ("baseline", "new")
RAMP_END = 1000  # the step by which a real quick run reaches its Gaussian budget (assumed)


def _config(variant: str):
    from pdgs.trainer.config import PRESETS, SpeedConfig

    cfg = PRESETS["quick"]
    if variant == "baseline":
        cfg = dataclasses.replace(cfg, speed=SpeedConfig())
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


def worker(variant: str, dataset: str, steps: int, warmup: int) -> dict:
    import torch

    from pdgs.trainer.train import Trainer

    cfg = _config(variant)
    out = tempfile.mkdtemp(prefix=f"pdgs-bench-{variant}-")
    tr = Trainer(dataset, out, cfg, progress=False)
    off = dataclasses.replace(cfg.densify, start=10**9)  # no densification inside the timed phases
    tr.densifier.cfg = off
    res = {"variant": variant, "threads": torch.get_num_threads(), "n0": len(tr.avatar),
           "speed": dataclasses.asdict(cfg.speed), "phases": {}, "compile_s": 0.0}

    def phase(name: str, step: int) -> None:
        tr.step = step
        plain, lost_warm = _timed(tr, warmup)
        timed, lost = _timed(tr, steps)
        res["compile_s"] += lost_warm + lost
        res["phases"][name] = {"step_s": statistics.median(timed), "mean_s": statistics.fmean(timed),
                               "n": len(tr.avatar), "steps": len(timed)}

    t0 = time.perf_counter()
    phase("s1_start", 0)
    res["first_phase_wall_s"] = time.perf_counter() - t0
    # grow to the budget: one densification with every Gaussian a candidate
    tr.densifier.cfg = dataclasses.replace(off, start=0, interval=1, grad_threshold=0.0)
    tr.train_step()
    tr.densifier.maybe_step(1, tr.avatar, tr.gopt)
    tr.densifier.cfg = off
    coarse = cfg.speed.coarse_steps
    if coarse > 0:
        phase("s1_coarse", min(coarse, cfg.canonical_steps) // 2)
    phase("s1_full", max(coarse, cfg.canonical_steps // 2))
    phase("s2", cfg.canonical_steps)
    t = time.perf_counter()
    tr.preview()
    res["preview_s"] = time.perf_counter() - t
    t = time.perf_counter()
    tr.save()
    res["checkpoint_s"] = time.perf_counter() - t
    res["cfg"] = {"canonical": cfg.canonical_steps, "joint": cfg.joint_steps, "coarse": coarse,
                  "densify_start": cfg.densify.start, "budget": cfg.densify.budget,
                  "previews": cfg.total_steps // 250, "checkpoints": cfg.total_steps // 250}
    return res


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


def run_variant(variant: str, args) -> dict:
    env = dict(os.environ)
    with tempfile.TemporaryDirectory(prefix="pdgs-inductor-") as cache:
        env["TORCHINDUCTOR_CACHE_DIR"] = cache  # cold compile for every variant
        if args.threads:
            env["OMP_NUM_THREADS"] = str(args.threads)
        cmd = [sys.executable, "-P", os.path.abspath(__file__), args.dataset, "--worker", variant,
               "--steps", str(args.steps), "--warmup", str(args.warmup)]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"benchmarks/train.py: the {variant} worker failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--steps", type=int, default=200, help="timed steps per phase (after the warm-up)")
    ap.add_argument("--warmup", type=int, default=10, help="untimed steps before each phase")
    ap.add_argument("--threads", type=int, default=0, help="OMP_NUM_THREADS for both (0: torch's default)")
    ap.add_argument("--worker", choices=VARIANTS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.dataset, args.steps, args.warmup)))
        return
    results = {}
    for v in VARIANTS:
        print(f"  {v} ...", file=sys.stderr, flush=True)
        results[v] = run_variant(v, args)
    base, new = results["baseline"], results["new"]
    print(f"\n## Training steps, quick preset on {args.dataset} ({base['threads']} threads, "
          f"{args.steps} timed steps per phase after {args.warmup})\n")
    print("| phase | baseline s/step (steps/s) | new s/step (steps/s) | Gaussians (base / new) | speed-up |")
    print("|---|---|---|---|---|")
    for name in ("s1_start", "s1_coarse", "s1_full", "s2"):
        a = base["phases"].get(name, base["phases"]["s1_full"] if name == "s1_coarse" else None)
        b = new["phases"].get(name)
        if a is None or b is None:
            continue
        print(f"| {name} | {a['step_s']:.3f} ({1 / a['step_s']:.2f}) | {b['step_s']:.3f} ({1 / b['step_s']:.2f}) "
              f"| {a['n']} / {b['n']} | {a['step_s'] / b['step_s']:.2f}x |")
    pa, pb = project(base), project(new)
    print("\n## Projected wall time of the whole preset, seconds\n")
    print("| part | baseline | new | ratio |")
    print("|---|---|---|---|")
    for k in ("stage1_s", "stage2_s", "compile_s", "previews_checkpoints_s", "total_s"):
        ratio = f"{pa[k] / pb[k]:.2f}x" if pb[k] > 0 else "-"
        print(f"| {k[:-2]} | {pa[k]:.0f} | {pb[k]:.0f} | {ratio} |")
    print(f"\nCompile time measured: baseline {base['compile_s']:.1f} s, new {new['compile_s']:.1f} s "
          "(the first compile and every recompile inside the timed phases).")


if __name__ == "__main__":
    main()
