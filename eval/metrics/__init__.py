"""Evaluation metrics for rendered talking heads (torch-free): image fidelity (PSNR, SSIM), mouth
landmarks (LMD, mediapipe and dlib), articulation (closure on /p b m/, opening correlation),
no-reference quality (BRISQUE, NIQE), the gate plot and the report / side-by-side video writers.

Heavy pieces (mediapipe, dlib, brisque, matplotlib) are imported only when used; see docs/metrics.md
for every metric's exact definition."""

from pdgs.eval.metrics.result import MetricValue, NotComputed, format_metric

__all__ = ["MetricValue", "NotComputed", "format_metric"]
