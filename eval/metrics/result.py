"""The metric result convention: every metric gives a float or a `NotComputed(reason)`, never a
made-up number, and the report says "not computed (reason)"."""

from __future__ import annotations

import math
from dataclasses import dataclass

_PREFIX = "not computed:"


@dataclass(frozen=True)
class NotComputed:
    """A metric that could not be computed here; `reason` says why and what would make it run."""

    reason: str

    def __post_init__(self):
        # accept reasons written as whole messages ("not computed: ...") and keep only the reason
        r = str(self.reason).strip()
        if r.lower().startswith(_PREFIX):
            r = r[len(_PREFIX):].strip()
        object.__setattr__(self, "reason", r)

    @property
    def message(self) -> str:
        """One line for logs and CLI output: "not computed: <reason>"."""
        return f"{_PREFIX} {self.reason}"

    def __str__(self) -> str:
        """The report cell: "not computed (<reason>)"."""
        return f"not computed ({self.reason})"


MetricValue = float | NotComputed


def format_metric(value: MetricValue | int | str, digits: int = 4) -> str:
    """Text for a report cell: fixed significant digits, "inf" for infinite PSNR, the reason when absent."""
    if isinstance(value, NotComputed):
        return str(value)
    if isinstance(value, bool | str):
        return str(value)
    if isinstance(value, int):
        return str(value)
    v = float(value)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}" if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-3) else f"{v:.{digits}f}"


def to_json(value: MetricValue | int | str):
    """JSON-safe form: NotComputed -> {"not_computed": reason}; non-finite floats -> "inf"/"-inf"/"nan"
    (strict JSON has no Infinity)."""
    if isinstance(value, NotComputed):
        return {"not_computed": value.reason}
    if isinstance(value, bool | str | int):
        return value
    v = float(value)
    if math.isfinite(v):
        return v
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def from_json(obj) -> MetricValue | int | str:
    """Inverse of `to_json`."""
    if isinstance(obj, dict) and set(obj) == {"not_computed"}:
        return NotComputed(str(obj["not_computed"]))
    if obj in ("inf", "-inf", "nan"):
        return float(obj)
    return obj
