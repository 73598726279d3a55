"""Praat TextGrid reading and writing (the long text format that Praat and the Montreal Forced Aligner
write; the short format is read too), so alignments can be brought in and inspected or corrected."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from pdgs.atomic import atomic_write_text
from pdgs.errors import FormatError

Interval = tuple[float, float, str]  # (start s, end s, label)


@dataclass(frozen=True)
class Tier:
    name: str
    intervals: tuple[Interval, ...]


def _fill(intervals, xmin: float, xmax: float) -> list[Interval]:
    """Praat wants tiers that tile [xmin, xmax]: fill holes with empty intervals."""
    out, t = [], xmin
    for s, e, lab in sorted(intervals):
        if s > t + 1e-6:
            out.append((t, s, ""))
        s = max(s, t)
        if e > s:
            out.append((s, e, lab))
            t = e
    if xmax > t + 1e-6:
        out.append((t, xmax, ""))
    return out


def _q(s: str) -> str:
    return '"' + s.replace('"', '""') + '"'


def format_textgrid(tiers: list[Tier], xmin: float, xmax: float) -> str:
    lines = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "", f"xmin = {xmin!r}",
             f"xmax = {xmax!r}", "tiers? <exists>", f"size = {len(tiers)}", "item []:"]
    for i, tier in enumerate(tiers, 1):
        ivs = _fill(tier.intervals, xmin, xmax)
        lines += [f"    item [{i}]:", '        class = "IntervalTier"', f"        name = {_q(tier.name)}",
                  f"        xmin = {xmin!r}", f"        xmax = {xmax!r}",
                  f"        intervals: size = {len(ivs)}"]
        for j, (s, e, lab) in enumerate(ivs, 1):
            lines += [f"        intervals [{j}]:", f"            xmin = {s!r}", f"            xmax = {e!r}",
                      f"            text = {_q(lab)}"]
    return "\n".join(lines) + "\n"


def write_textgrid(path: str | os.PathLike, tiers: list[Tier], xmin: float, xmax: float) -> None:
    atomic_write_text(path, format_textgrid(tiers, xmin, xmax))


# strings, then bracketed indices "[3]" (skipped, as Praat does), numbers, and words (skipped)
_TOKEN = re.compile(r'"((?:[^"]|"")*)"|\[[0-9]*\]|([-+0-9.eE]+(?![A-Za-z_]))|<exists>|([A-Za-z_]+)')


def _tokens(text: str) -> list:
    toks = []
    for m in _TOKEN.finditer(text):
        if m.group(1) is not None:
            toks.append(("s", m.group(1).replace('""', '"')))
        elif m.group(2) is not None:
            try:
                toks.append(("n", float(m.group(2))))
            except ValueError:
                continue
    return toks


def parse_textgrid(text: str, source: str = "TextGrid") -> list[Tier]:
    """Interval tiers of a TextGrid (point tiers are skipped). Works on both long and short formats by
    reading the sequence of strings and numbers, which is what Praat itself does."""
    if "ooTextFile" not in text[:200]:
        raise FormatError(f"{source}: not a Praat TextGrid (no 'ooTextFile' header)")
    toks = _tokens(text)
    try:
        pos = 2  # "ooTextFile", "TextGrid"
        assert toks[0][1] == "ooTextFile" and toks[1][1] == "TextGrid"
        pos += 2  # xmin, xmax
        n_tiers = int(toks[pos][1])
        pos += 1
        tiers = []
        for _ in range(n_tiers):
            cls, name = toks[pos][1], toks[pos + 1][1]
            n = int(toks[pos + 4][1])
            pos += 5
            if cls == "IntervalTier":
                ivs = []
                for _ in range(n):
                    s, e, lab = toks[pos][1], toks[pos + 1][1], toks[pos + 2][1]
                    ivs.append((float(s), float(e), str(lab)))
                    pos += 3
                tiers.append(Tier(str(name), tuple(ivs)))
            else:  # TextTier: time, mark
                pos += 2 * n
    except (IndexError, AssertionError, TypeError, ValueError):
        raise FormatError(f"{source}: malformed TextGrid") from None
    return tiers


def read_textgrid(path: str | os.PathLike) -> list[Tier]:
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FormatError(f"{path}: cannot read TextGrid ({exc.strerror})") from None
    for enc in ("utf-8-sig", "utf-16"):
        try:
            return parse_textgrid(raw.decode(enc), str(path))
        except (UnicodeDecodeError, FormatError):
            continue
    raise FormatError(f"{path}: not a readable Praat TextGrid")


def phone_tier(tiers: list[Tier], source: str = "TextGrid") -> Tier:
    """The phone tier: named 'phones' (MFA), else any tier whose name contains 'phone', else the last."""
    if not tiers:
        raise FormatError(f"{source}: no interval tiers")
    for t in tiers:
        if t.name.lower() == "phones":
            return t
    for t in tiers:
        if "phone" in t.name.lower():
            return t
    return tiers[-1]
