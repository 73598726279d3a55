"""The evaluation report: metrics.json (machine-readable) and report.md (a table that says what each
number is: full-frame vs face-crop PSNR above all), an ablation table comparing several avatars, and
the side-by-side review video writer."""

from __future__ import annotations

import json
import os
from pathlib import Path

from pdgs.atomic import atomic_write_text
from pdgs.eval.metrics.result import MetricValue, NotComputed, format_metric, from_json, to_json
from pdgs.eval.metrics.video import SideBySideWriter, side_by_side, side_by_side_writer

__all__ = ["DESCRIPTIONS", "SideBySideWriter", "label", "ladder_table", "read_ladder", "read_metrics", "side_by_side",
           "side_by_side_writer", "write_report"]
REPORT_VERSION = 1

# What the standard keys mean; a key not listed here is reported under its own name.
DESCRIPTIONS = {
    "psnr_full": ("PSNR full frame (dB)", "higher", "10 log10(1/MSE) over the whole composited frame"),
    "psnr_face": ("PSNR face crop (dB)", "higher", "same, on the square face crop around the real landmarks"),
    "psnr_mouth": ("PSNR mouth box (dB)", "higher", "on the lip landmarks' box, 1/4 mouth width margin"),
    "psnr_torso": ("PSNR torso (dB)", "higher", "person mask outside the (dilated) face hull"),
    "psnr_edge": ("PSNR silhouette band (dB)", "higher", "6 px either side of the person mask's edge"),
    "psnr_eyes": ("PSNR eyes box (dB)", "higher", "the eye contours' and brows' box, 1/4 of its height margin"),
    "psnr_eyes_closed": ("PSNR eyes box, closed lids (dB)", "higher", "same, on the frames with blink >= 0.5"),
    "tracked_psnr_full": ("PSNR full frame, tracked motion (dB)", "higher",
                          "the test frames rendered with the dataset's tracked deformation: the Gaussians' own error"),
    "tracked_psnr_face": ("PSNR face crop, tracked motion (dB)", "higher", "same, on the face crop"),
    "tracked_psnr_mouth": ("PSNR mouth box, tracked motion (dB)", "higher", "same, on the mouth box"),
    "tracked_psnr_eyes": ("PSNR eyes box, tracked motion (dB)", "higher", "same, on the eyes box"),
    "tracked_psnr_eyes_closed": ("PSNR eyes box, closed lids, tracked motion (dB)", "higher",
                                 "same, on the frames with blink >= 0.5"),
    "tracked_ssim_full": ("SSIM full frame, tracked motion", "higher", "same frames"),
    "tracked_lmd_dlib": ("LMD dlib 48-67, tracked motion (px)", "lower",
                         "the tracked deformation's frames: the LMD the Gaussians leave, the rest is the model's"),
    "tracked_lmd_mediapipe": ("LMD mediapipe lips, tracked motion (px)", "lower", "same, mediapipe's 40 lip points"),
    "psnr_face_tracked_upper": ("PSNR face crop, tracked upper face (dB)", "higher",
                                "the model's motion with eyes, brows and forehead tracked: their share of its cost"),
    "psnr_face_tracked_lower": ("PSNR face crop, tracked lower face (dB)", "higher",
                                "the model's motion with the lips, jaw and chin tracked: their share of its cost"),
    "error_share_mouth": ("Share of the squared error, mouth box", "", "of all pixels' squared error, all test frames"),
    "error_share_torso": ("Share of the squared error, torso", "", "same, the torso (regions overlap)"),
    "error_share_edge": ("Share of the squared error, silhouette band", "", "same, the 6 px band"),
    "error_share_eyes": ("Share of the squared error, eyes box", "", "same, the eyes box"),
    "ssim_full": ("SSIM full frame", "higher", "Gaussian 11x11, sigma 1.5, mean over channels"),
    "ssim_face": ("SSIM face crop", "higher", "same, on the face crop"),
    "lpips": ("LPIPS (AlexNet)", "lower", "inputs in [-1, 1], user-supplied weights"),
    "lmd_dlib": ("LMD dlib 48-67 (px)", "lower", "the field's LMD: centred 68-point mouth"),
    "lmd_mediapipe": ("LMD mediapipe lips (px)", "lower", "centred, on mediapipe's 40 lip points"),
    "closure_error": ("Closure error /p b m/ (px)", "lower", "mean abs gap error on bilabial frames"),
    "opening_corr": ("Mouth opening correlation", "higher", "Pearson r of inner-lip gaps, rendered vs real"),
    "brisque": ("BRISQUE (rendered)", "lower", "no-reference, LIVE-trained SVR"),
    "brisque_real": ("BRISQUE (real)", "lower", "the real frames' own score, for scale"),
    "niqe": ("NIQE (rendered)", "lower", "no-reference, pristine MVG distance"),
    "niqe_real": ("NIQE (real)", "lower", "the real frames' own score, for scale"),
    "sync_conf": ("Sync LSE-C (rendered)", "higher", "SyncNet confidence"),
    "sync_dist": ("Sync LSE-D (rendered)", "lower", "SyncNet distance"),
    "sync_conf_real": ("Sync LSE-C (real)", "higher", "the real video's own score"),
    "frames": ("Frames evaluated", "", ""),
    "resolution": ("Render size (px)", "", "frames are compared at this size"),
    "opening_mae": ("Mouth opening error (px)", "lower", "mean abs inner-lip gap error over all test frames"),
    "static_lmd_mediapipe": ("No-motion LMD mediapipe (px)", "lower", "the canonical avatar alone, real poses"),
    "static_closure_error": ("No-motion closure error (px)", "lower", "the canonical avatar alone"),
    "static_opening_corr": ("No-motion opening correlation", "higher", "the canonical avatar alone"),
    "static_opening_mae": ("No-motion opening error (px)", "lower", "the canonical avatar alone"),
    "player_fps": ("Player FPS", "higher", "the player's deform + render + composite per frame on the present adapter"),
    "closure_rate": ("Closure rate /p b m/, test split", "higher",
                     "share of bilabial segments whose min lip gap (+-1 frame) < 0.06 (closure ladder)"),
    "closure_rate_real": ("Closure rate /p b m/, real test frames", "", "the real speaker's own, same frames"),
    "median_segment_min": ("Median /p b m/ segment min gap, test split", "lower", "lip gap / mouth width"),
    "new_speech_closure_rate": ("Closure rate /p b m/, new speech (mean)", "higher",
                                "mean over the --speech rows of the closure ladder"),
    "new_speech_pooled_closure": ("Closure rate /p b m/, new speech (pooled)", "higher",
                                  "closed segments / segments over all the --speech rows"),
    "new_speech_segments": ("/p b m/ segments, new speech", "", "how many the pooled rate counts"),
    "new_speech_median_segment_min": ("Median segment min gap, new speech", "lower",
                                      "median over the --speech rows of their median segment minima"),
    "new_speech_open_vowel_gap": ("Open-vowel gap, new speech", "higher",
                                  "median over the --speech rows of their open-vowel gaps"),
    "new_speech_lip_jitter": ("Lip jitter, new speech", "",
                              "median over the --speech rows of their lip jitter (the real speaker's: the "
                              "ladder's real-frames row)"),
    "new_speech_upper_face_motion": ("Upper face motion, new speech (mm)", "",
                                     "median over the --speech rows of the eye and brow points' median motion "
                                     "(the mesh the model drives)"),
    "new_speech_upper_face_vs_real": ("Upper face motion, new speech / own speech", "",
                                      "that motion over the speaker's own, tracked (1: as much as he moves)"),
    "train_speech_closure_rate": ("Closure rate /p b m/, training speech", "higher",
                                  "the model on the clip's own training-split speech (closure ladder)"),
    "gate_mean": ("LFM gate mean, test split", "", "mean over frames of the mean gate activation"),
    "gate_std": ("LFM gate variation, test split", "higher", "std over frames of the mean gate activation"),
    "model_bytes": ("Model size (bytes)", "lower", "the player bundle: PLY, ONNX, binding, tracks, plate"),
    "new_speech_gate_std": ("LFM gate variation, new speech", "higher",
                            "std over the --speech rows' frames of the mean gate activation"),
}
# the gate's mean per phone class on new speech (eval/metrics/gate_classes.py): does it go with the phonemes?
DESCRIPTIONS.update({f"new_speech_gate_{c}": (f"LFM gate on {name}, new speech", "",
                                               f"mean gate over the --speech rows' {name} frames")
                     for c, name in (("bilabial", "/p b m/"), ("labiodental", "/f v/"), ("rounded", "/uw ow w/"),
                                     ("open_vowel", "open vowels"), ("silence", "silence"))})

# The error shares of the frames with the tracked deformation: the same regions, named after them.
DESCRIPTIONS.update({f"tracked_{key}": (f"{name}, tracked motion", "",
                                         "the same share of the frames with the tracked deformation")
                     for key, (name, _, _) in list(DESCRIPTIONS.items()) if key.startswith("error_share_")})


def label(key: str) -> str:
    return DESCRIPTIONS.get(key, (key, "", ""))[0]


def _esc(text: str) -> str:
    return text.replace("|", "\\|")  # a pipe inside a reason must not split the table cell


def _cell(value) -> str:
    return _esc(format_metric(value))


def write_report(out_dir: str | os.PathLike, metrics: dict[str, MetricValue | int | str],
                 compare: dict[str, dict[str, MetricValue | int | str]] | None = None,
                 title: str = "PD-GS evaluation", ladder=None, extra_json: dict | None = None,
                 extra_lines: list[str] | None = None) -> tuple[Path, Path]:
    """Write out_dir/metrics.json and out_dir/report.md (both atomically); returns their paths.

    metrics: metric key -> float | NotComputed (| int | str for counts and notes); standard keys in
    DESCRIPTIONS. compare: avatar name -> such a dict, for the ablation table (rows avatars, columns
    the union of their keys in first-seen order). ladder: the closure ladder's rows (objects with
    `to_dict()`, pdgs.eval.ladder.LadderRow), under "ladder" in metrics.json and as a table. extra_json:
    more top-level entries of metrics.json, extra_lines: more report lines at the end, after the comparison and
    the ladder (the ablation's summary, eval/ablation.py; the mouth crops' pictures)."""
    out = Path(out_dir)
    doc = {"report_version": REPORT_VERSION, "metrics": {k: to_json(v) for k, v in metrics.items()}}
    if compare:
        doc["compare"] = {name: {k: to_json(v) for k, v in m.items()} for name, m in compare.items()}
    if ladder:
        doc["ladder"] = [_json_row(r.to_dict()) for r in ladder]
    doc.update(extra_json or {})
    json_path, md_path = out / "metrics.json", out / "report.md"
    atomic_write_text(json_path, json.dumps(doc, indent=2, allow_nan=False) + "\n")

    lines = [f"# {title}", "",
             "PSNR full frame is over the whole composited frame; PSNR face crop is over the square box "
             "around the real frame's face landmarks (see docs/metrics.md).", "",
             "| metric | value | better | definition |", "|---|---|---|---|"]
    for k, v in metrics.items():
        name, better, definition = DESCRIPTIONS.get(k, (k, "", ""))
        lines.append(f"| {_esc(name)} | {_cell(v)} | {better} | {_esc(definition)} |")
    not_computed = [k for k, v in metrics.items() if isinstance(v, NotComputed)]
    if not_computed:
        lines += ["", f"Not computed here: {', '.join(label(k) for k in not_computed)}."]
    if compare:
        keys: list[str] = []
        for m in compare.values():
            keys += [k for k in m if k not in keys]
        lines += ["", "## Comparison", "",
                  "| avatar | " + " | ".join(_esc(label(k)) for k in keys) + " |",
                  "|---|" + "---|" * len(keys)]
        reasons: list[str] = []  # long reasons once, under the table, instead of in every row

        def cmp_cell(m, k):
            if k not in m:
                return "-"
            v = m[k]
            if isinstance(v, NotComputed):
                if v.reason not in reasons:
                    reasons.append(v.reason)
                return f"not computed [{reasons.index(v.reason) + 1}]"
            return _cell(v)

        for name, m in compare.items():
            lines.append(f"| {_esc(name)} | " + " | ".join(cmp_cell(m, k) for k in keys) + " |")
        if reasons:
            lines += [""] + [f"[{i + 1}] not computed: {r}  " for i, r in enumerate(reasons)]
    if ladder:
        lines += ladder_table([r.to_dict() for r in ladder])
    lines += extra_lines or []
    atomic_write_text(md_path, "\n".join(lines) + "\n")
    return json_path, md_path


LADDER_COLUMNS = (("closure_rate", "closure rate"), ("median_segment_min", "median segment min"),
                  ("rest_gap", "rest gap"), ("open_vowel_gap", "open-vowel gap"),
                  ("rounding_ratio", "rounding ratio"), ("lip_jitter", "lip jitter"),
                  ("upper_face_motion", "upper face (mm)"))


OLDER = NotComputed("not measured (the report is older than this column)")  # a ladder row without a column


def _json_row(row: dict) -> dict:
    return {k: ({kk: to_json(vv) for kk, vv in v.items()} if k == "real" else to_json(v)) for k, v in row.items()}


def ladder_table(rows: list[dict]) -> list[str]:
    """Markdown lines of the closure ladder: per row each statistic, the real frames' value on the
    same frames in brackets; NotComputed as "-" with the reasons listed below."""
    lines = ["", "## Closure ladder", "",
             "Lip gap = inner-lip gap / mouth width (mediapipe 13-14 over 61-291). Each cell: the stage's value "
             "[the real frames' on the same frames; for new speech, over the clip]. A /p b m/ segment is closed "
             "when its minimum gap (one frame of margin each side) is below 0.06. Upper face: the median over "
             "frames of the mean motion of the eye and brow points of the mesh shown (mm) [the tracked mesh's] "
             "(docs/metrics.md).", "",
             "| stage | frames | /p b m/ segments | " + " | ".join(t for _, t in LADDER_COLUMNS) + " | scope |",
             "|---|---|---|" + "---|" * len(LADDER_COLUMNS) + "---|"]
    reasons: list[str] = []

    def fmt(v):
        if isinstance(v, NotComputed):
            if v.reason not in reasons:
                reasons.append(v.reason)
            return f"- [{reasons.index(v.reason) + 1}]"
        return format_metric(v, 3)

    for r in rows:
        real = r.get("real") or {}
        cells = [_pair_cell(r.get(k, OLDER), real[k], fmt) if k in real else fmt(r.get(k, OLDER))
                 for k, _ in LADDER_COLUMNS]
        lines.append(f"| {_esc(r['row'])} | {r['frames']} | {r['n_segments']} | " + " | ".join(_esc(c) for c in cells)
                     + f" | {_esc(r['scope'])} |")
    if reasons:
        lines += [""] + [f"[{i + 1}] not computed: {_esc(x)}  " for i, x in enumerate(reasons)]
    return lines


def _pair_cell(value, real, fmt) -> str:
    """"value [real]"; one "- [n]" where neither was computed for the same reason."""
    if isinstance(value, NotComputed) and isinstance(real, NotComputed) and value.reason == real.reason:
        return fmt(value)
    return f"{fmt(value)} [{fmt(real)}]"


def read_ladder(path: str | os.PathLike) -> list[dict]:
    """The closure ladder rows of a metrics.json ([] when it has none), NotComputed restored."""
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    return [{k: ({kk: from_json(vv) for kk, vv in v.items()} if k == "real" else from_json(v)) for k, v in r.items()}
            for r in doc.get("ladder", [])]


def read_metrics(path: str | os.PathLike) -> tuple[dict, dict | None]:
    """(metrics, compare or None) from a metrics.json, NotComputed and infinities restored."""
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    metrics = {k: from_json(v) for k, v in doc["metrics"].items()}
    compare = doc.get("compare")
    if compare is not None:
        compare = {n: {k: from_json(v) for k, v in m.items()} for n, m in compare.items()}
    return metrics, compare
