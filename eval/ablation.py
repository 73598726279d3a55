"""The fusion ablation over seeds: `pdgs-eval DATASET --compare gated=RUN,RUN concat=RUN,RUN ...`.

Each variant (a name and its runs, one per seed) gets the mean, the smallest and the largest value of
the key metrics over its runs; each other variant's difference to the first variant is called real
only where it exceeds the seed spread (the larger of the two variants' max - min), and "within the
seed spread" otherwise. A variant with one run has no spread, and no verdict is given for it.

Formats: `summarize` -> {variant: {key: {"mean", "min", "max", "n"}}} (keys a run did not measure, or
measured as NotComputed, are left out of that run's values); `verdicts` -> [{"variant", "key",
"difference", "spread", "verdict"}]; both go into metrics.json under "ablation"."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdgs.errors import PdgsError
from pdgs.eval.metrics.report import label
from pdgs.eval.metrics.result import NotComputed, format_metric

# What the ablation is about, in the table's order: closures on new speech and on the clip's own
# speech, how far the closed lips meet, the field's LMD, image quality, how much the gate varies.
SUMMARY_KEYS = ("new_speech_pooled_closure", "train_speech_closure_rate", "new_speech_median_segment_min",
                "new_speech_open_vowel_gap", "lmd_dlib", "psnr_full", "psnr_mouth", "gate_mean", "gate_std")
EXCEEDS, WITHIN = "exceeds the seed spread", "within the seed spread"


def parse_compare(entries: list[str]) -> list[tuple[str, str, Path]]:
    """`--compare` entries -> [(variant, run name, run path)] in order. An entry is a run (its
    folder's name is the variant) or VARIANT=RUN[,RUN...] (the runs are seeds of one variant).
    Run names are the folders' names, or VARIANT-i where those repeat."""
    pairs: list[tuple[str, Path]] = []
    for entry in entries:
        variant, sep, runs = entry.partition("=")
        if not sep:
            pairs.append((Path(entry.rstrip("/")).name, Path(entry)))
            continue
        paths = [Path(p) for p in runs.split(",") if p]
        if not variant or not paths:
            raise PdgsError(f"--compare {entry!r}: give VARIANT=RUN[,RUN...] or a run folder")
        pairs += [(variant, p) for p in paths]
    variants = [v for v, _ in pairs]
    if len(set(variants)) == len(variants) and not any("=" in e for e in entries):
        return [(v, v, p) for v, p in pairs]
    names = [p.name for _, p in pairs]
    if len(set(names)) < len(names):
        count: dict[str, int] = {}
        names = []
        for v, _ in pairs:
            count[v] = count.get(v, 0) + 1
            names.append(f"{v}-{count[v]}")
    return [(v, n, p) for (v, p), n in zip(pairs, names, strict=True)]


def summarize(results: dict[str, dict], members: dict[str, list[str]],
              keys: tuple[str, ...] = SUMMARY_KEYS) -> dict[str, dict[str, dict]]:
    """results: run name -> metrics; members: variant -> its run names. -> variant -> key -> stats."""
    out: dict[str, dict[str, dict]] = {}
    for variant, names in members.items():
        out[variant] = {}
        for k in keys:
            values = [float(results[n][k]) for n in names
                      if k in results[n] and not isinstance(results[n][k], NotComputed)]
            if values:
                out[variant][k] = {"mean": float(np.mean(values)), "min": min(values), "max": max(values),
                                   "n": len(values)}
    return out


def verdicts(summary: dict[str, dict[str, dict]]) -> list[dict]:
    """Each variant after the first against the first, key by key, where both have >= 2 runs."""
    variants = list(summary)
    if not variants:
        return []
    ref = summary[variants[0]]
    out = []
    for variant in variants[1:]:
        for k, s in summary[variant].items():
            r = ref.get(k)
            if r is None or r["n"] < 2 or s["n"] < 2:
                continue
            diff = s["mean"] - r["mean"]
            spread = max(r["max"] - r["min"], s["max"] - s["min"])
            out.append({"variant": variant, "key": k, "difference": diff, "spread": spread,
                        "verdict": EXCEEDS if exceeds(diff, spread) else WITHIN})
    return out


def exceeds(difference: float, spread: float) -> bool:
    """|difference| > spread, a tie within float rounding counted as within: rates over one segment
    count (4 of 14 closed segments more, against seeds 4 of 14 apart) tie exactly but round apart."""
    return abs(difference) > spread and not np.isclose(abs(difference), spread, rtol=1e-9, atol=1e-12)


def markdown(summary: dict[str, dict[str, dict]], found: list[dict]) -> list[str]:
    """The report's lines: mean [min, max] (n runs) per variant and key; the verdicts below."""
    keys = [k for k in SUMMARY_KEYS if any(k in s for s in summary.values())]
    lines = ["", "## Ablation over seeds", "",
             "Each cell: the mean over the variant's runs [smallest, largest] (runs). A difference to the first "
             "variant counts only where it exceeds the seed spread (the larger max - min of the two).", "",
             "| variant | " + " | ".join(label(k) for k in keys) + " |", "|---|" + "---|" * len(keys)]
    for variant, s in summary.items():
        cells = []
        for k in keys:
            if k not in s:
                cells.append("-")
                continue
            v = s[k]
            cells.append(f"{format_metric(v['mean'], 3)} [{format_metric(v['min'], 3)}, "
                         f"{format_metric(v['max'], 3)}] ({v['n']})")
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    if found:
        first = next(iter(summary))
        lines += ["", f"Against {first}:", ""]
        for f in found:
            lines.append(f"- {f['variant']}, {label(f['key'])}: {f['difference']:+.3f} ({f['verdict']}, "
                         f"spread {f['spread']:.3f})")
    return lines
