"""How close the live phone tracks come to the offline forced alignment of the transcript: each
speech file (with its .txt beside it) pushed in 40 ms chunks through the text aligner
(pdgs.phonemes.text_live, the TTS case) and the blind phone recogniser (pdgs.phonemes.live);
per file the share of frame tokens equal to the offline alignment's, the same on its /p b m/
frames, the phone track's delay (p50 / p95 / max), the CPU time as a share of the audio's length,
and how many seconds of the text aligner's phones were given inside a word still running (the
delay bound's rule).

    .venv/bin/python -P benchmarks/live_phones.py [SPEECH ...] [--commit-delay S] [--max-delay S]

Default speech: the shared LJSpeech 0001-0004 and JFK clips and the repository's two fixtures."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from pdgs.timebase import SAMPLE_RATE

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("PDGS_SHARED_DATA", ROOT.parent / "shared" / "data"))
DEFAULT = [SHARED / "speech" / f"{n}.flac" for n in ("lj001_0001", "lj001_0002", "lj001_0003", "lj001_0004",
                                                       "jfk_11s")] + \
          [ROOT / "tests" / "fixtures" / "speech" / f"{n}.flac" for n in ("peter", "mother")]
CHUNK = 640


def run(phones, audio: np.ndarray, text: str | None) -> tuple[np.ndarray, float]:
    """-> the frame tokens, CPU seconds."""
    if text is not None:
        phones.push_text(text, 0)
    got, t0 = [], time.process_time()
    for pos in range(0, audio.size, CHUNK):
        phones.push(audio[pos:pos + CHUNK])
        got.append(phones.tokens())
    phones.flush()
    got.append(phones.tokens())
    return np.concatenate(got), time.process_time() - t0


def main(argv=None) -> int:
    from pdgs.features import load_audio
    from pdgs.phonemes import BILABIALS, clean_intervals, phone_to_id, tokens_for_frames
    from pdgs.phonemes.g2p import normalize_words
    from pdgs.phonemes.live import LivePhones
    from pdgs.phonemes.sphinx import force_align
    from pdgs.phonemes.text_live import MAX_DELAY_S, TextPhones

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("speech", nargs="*", type=Path, default=DEFAULT)
    ap.add_argument("--commit-delay", type=float, default=0.2)
    ap.add_argument("--max-delay", type=float, default=MAX_DELAY_S, help="the text aligner's delay bound, s")
    args = ap.parse_args(argv)
    bilabial = [phone_to_id(p) for p in BILABIALS]
    print(f"live phones against the offline forced alignment: 40 ms chunks, commit {1000 * args.commit_delay:.0f}"
          f" ms, text bound {1000 * args.max_delay:.0f} ms, {os.cpu_count()} CPU cores", file=sys.stderr)
    print(f"{'speech':<14} {'source':<11} {'tokens equal':>12} {'/p b m/ equal':>13} "
          f"{'delay p50/p95/max':>22} {'CPU/real time':>13} {'inside running words':>20}")
    for path in args.speech:
        audio, text = load_audio(path), path.with_suffix(".txt").read_text()
        t = -(-audio.size // CHUNK)
        ref = tokens_for_frames(clean_intervals(force_align(audio, normalize_words(text))["phones"],
                                                audio.size / SAMPLE_RATE), t)
        isb = np.isin(ref, bilabial)
        for name, phones, given in (("text", TextPhones(args.commit_delay, args.max_delay), text),
                                    ("recognised", LivePhones(args.commit_delay), None)):
            tokens, cpu = run(phones, audio, given)
            d = 1000 * np.array(phones.delays_s[: t - 10])  # the last frames come at the flush
            bil = f"{np.mean(tokens[isb] == ref[isb]):.2f} ({isb.sum()})" if isb.any() else "-"
            print(f"{path.stem:<14} {name:<11} {np.mean(tokens == ref):>12.2f} {bil:>13} "
                  f"{np.percentile(d, 50):>8.0f}/{np.percentile(d, 95):.0f}/{d.max():.0f} ms "
                  f"{cpu / (audio.size / SAMPLE_RATE):>13.2f} {getattr(phones, 'provisional_s', 0.0):>18.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
