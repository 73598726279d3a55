"""`pdgs-play BUNDLE --audio speech.wav`: make a bundle's avatar speak. Speech -> features and
phonemes -> ONNX motion -> per frame: GPU deform + render in one submit -> composite over the
plate -> an mp4, a folder of PNGs or a real-time window."""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from pdgs.errors import FormatError, PdgsError, exit_code_of
from pdgs.player.bundle import Bundle, load_bundle
from pdgs.timebase import FPS


class BundlePlayer:
    """The per-frame GPU path of a bundle: frame(D [V, 3], pose [4, 4]) -> image [H, W, 3] float32."""

    def __init__(self, bundle: Bundle, timing: bool = False, device=None):
        from pdgs.player.gpu.deform import GpuDeformer
        from pdgs.player.gpu.renderer import GpuRenderer

        self.bundle = bundle
        self.renderer = GpuRenderer(device, timing=timing)
        self.renderer.set_scene(bundle.cloud)
        self.deformer = GpuDeformer(self.renderer, bundle.canonical_means, bundle.canonical_quats, bundle.group,
                                    bundle.bind_vertices, bundle.bind_weights, bundle.num_vertices,
                                    bundle.follow, bundle.reference_pose)
        self.camera = bundle.camera
        self.background = bundle.background  # [H, W, 3]
        self.gpu_ms: dict[str, list[float]] = defaultdict(list)

    def render(self, deform: np.ndarray | None, pose: np.ndarray, torso: np.ndarray | None = None):
        """Deform and render in one submit -> RenderResult (image over black, alpha). torso [3, 4]: the
        torso's motion (bundle.torso_motion of the pose's track frame); None: at the reference."""
        self.deformer.set_frame(deform, pose, torso)
        result = self.renderer.render(self.camera)
        for k, v in (result.timings_ms or {}).items():
            self.gpu_ms[k].append(v)
        return result

    def composite(self, result) -> np.ndarray:
        """rgb + (1 - alpha) * plate -> [H, W, 3] float32 in [0, 1]."""
        return np.clip(result.image + (1.0 - result.alpha)[..., None] * self.background, 0.0, 1.0)

    def frame(self, deform: np.ndarray | None, pose: np.ndarray, torso: np.ndarray | None = None) -> np.ndarray:
        return self.composite(self.render(deform, pose, torso))

    def warm(self) -> None:
        """Render one frame at the reference pose and forget it (its GPU timings too): the first
        render creates the pipelines (obama on lavapipe: 1.09 s, then 0.11 s a frame), which a
        live clock must not wait on."""
        self.frame(None, self.bundle.reference_pose)
        self.gpu_ms.clear()


@dataclass
class Performance:
    """What a playback did: frame count and wall seconds per stage (and GPU ms per frame)."""

    frames: int = 0
    wall_s: dict[str, float] = field(default_factory=dict)
    gpu_ms: dict[str, float] = field(default_factory=dict)  # mean per frame, from timestamps
    total_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def add(self, stage: str, seconds: float) -> None:
        self.wall_s[stage] = self.wall_s.get(stage, 0.0) + seconds

    @property
    def fps(self) -> float:
        return self.frames / self.total_s if self.total_s > 0 else 0.0

    def table(self) -> str:
        """A plain-text table: stage, total ms, ms per frame."""
        n = max(self.frames, 1)
        rows = [("stage", "total ms", "ms/frame")]
        for k, v in self.wall_s.items():
            rows.append((k, f"{1000 * v:.1f}", f"{1000 * v / n:.2f}"))
        for k, v in self.gpu_ms.items():
            rows.append((f"  gpu {k}", f"{v * n:.1f}", f"{v:.2f}"))
        rows.append(("total", f"{1000 * self.total_s:.1f}", f"{1000 * self.total_s / n:.2f}"))
        lines = [f"{a:<18} {b:>10} {c:>9}" for a, b, c in rows]
        if "shown" in self.extra:
            lines.append(f"window: {self.extra['shown']} frames shown, {self.extra['skipped']} skipped to keep "
                         f"sync (the window stage includes their render and composite)")
        if "asr" in self.extra:
            a = self.extra["asr"]
            lines.append(f"asr: {a['backend']} {a['model'] or ''}, confidence {a['confidence']:.2f}, "
                         f"{1000 * a['seconds']:.0f} ms (inside phonemes)")
        lines.append(f"{self.frames} frames, {self.fps:.2f} frames/s end to end")
        return "\n".join(lines)


def prepare_motion(bundle: Bundle, speech, pose_mode: str, perf: Performance):
    """-> deform [T, V, 3], poses [T, 4, 4], torso motion [T, 3, 4], gate [T] for the speech's T frames."""
    from pdgs.player.motion import MotionModel, playback_torso, playback_tracks

    t0 = time.perf_counter()
    poses, blink = playback_tracks(bundle, speech.num_frames, pose_mode)
    torso = playback_torso(bundle, speech.num_frames, pose_mode)
    model = MotionModel.of(bundle)
    # rests in the speech's pauses; nothing said (idle): a listening face, every frame a long pause
    # (the mouth at the closed-lip neutral, the eyes blinking as the tracks say)
    deform, gate = model.run(speech.features, speech.tokens, blink, audio=None if speech.idle else speech.audio)
    if deform.shape[1:] != (bundle.num_vertices, 3):
        raise FormatError(f"{bundle.motion_path}: deform has {deform.shape[1:]} per frame, the manifest says "
                          f"[{bundle.num_vertices}, 3]")
    if speech.idle:
        still = np.zeros(len(deform), np.float32)
        deform = model.rest(deform, still, still)
    perf.add("motion", time.perf_counter() - t0)
    return deform, poses, torso, gate


def play(bundle_path, audio_path, output, transcript=None, textgrid=None, pose_mode: str = "loop",
         timing: bool = False, log=None, asr=None, asr_model=None, progress: bool = False) -> Performance:
    """Play speech through a bundle into `output` (an object with write(frame), or "window").

    output: an output.Mp4Output/FramesOutput factory `make(bundle) -> sink`, or the string "window".
    progress: a progress bar on stderr (frames, frames/s, ETA) while writing an mp4 or frames.
    log: where warnings go (default: sys.stderr at the time of the call)."""
    log = sys.stderr if log is None else log
    from pdgs.player.speech import prepare_speech

    start = time.perf_counter()
    perf = Performance()
    if output == "window":
        from pdgs.player.window import check_display

        check_display()  # before any work: a missing display is the user's first thing to know
    bundle = load_bundle(bundle_path)
    if abs(bundle.fps - FPS) > 1e-9:
        raise FormatError(f"{bundle.root}: fps {bundle.fps:g}; this player plays {FPS} fps bundles")
    perf.add("load", time.perf_counter() - start)
    speech = prepare_speech(audio_path, transcript, textgrid, asr, asr_model)
    for k, v in speech.timings_s.items():
        perf.add(k, v)
    for w in speech.phoneme_info.get("warnings", []):
        print(f"pdgs-play: warning: {w}", file=log)
    perf.extra["phonemes_source"] = speech.phoneme_info.get("source")
    if speech.idle and speech.phoneme_info.get("source") != "silence":
        print(f"pdgs-play: warning: {audio_path}: no voiced phone found: an idle clip with the rest face", file=log)
    asr_info = speech.phoneme_info.get("asr")
    if asr_info:  # the recogniser is part of the result: say which one heard the words, how surely
        perf.extra["asr"] = asr_info
        print(f"pdgs-play: words by {asr_info['backend']} {asr_info['model'] or ''} (confidence "
              f"{asr_info['confidence']:.2f}), phonemes: {perf.extra['phonemes_source']}", file=log)
    deform, poses, torso, _ = prepare_motion(bundle, speech, pose_mode, perf)
    t0 = time.perf_counter()
    player = BundlePlayer(bundle, timing=timing)
    perf.add("gpu setup", time.perf_counter() - t0)
    T = speech.num_frames

    def render_frame(t: int) -> np.ndarray:
        t0 = time.perf_counter()
        result = player.render(deform[t], poses[t], torso[t])
        t1 = time.perf_counter()
        frame = player.composite(result)
        perf.add("render", t1 - t0)
        perf.add("composite", time.perf_counter() - t1)
        return frame

    if output == "window":
        from pdgs.player.window import play_window

        stats = play_window(render_frame, T, bundle.camera.width, bundle.camera.height, speech.audio,
                            FPS, title=f"pdgs-play {bundle.manifest.get('name', '')}", log=log,
                            device=player.renderer.device)
        perf.add("window", stats["seconds"])
        perf.frames = stats["shown"]
        perf.extra.update(stats)
    else:
        from tqdm import tqdm

        sink = output(bundle)
        bar = tqdm(total=T, desc="pdgs-play", unit="frame", file=sys.stderr, disable=not progress,
                   dynamic_ncols=True)
        try:
            for t in range(T):
                frame = render_frame(t)
                t0 = time.perf_counter()
                sink.write(frame)
                perf.add("encode", time.perf_counter() - t0)
                bar.update(1)
            t0 = time.perf_counter()
            sink.close()
            perf.add("encode", time.perf_counter() - t0)
        except BaseException:
            sink.abort()
            raise
        finally:
            bar.close()
        perf.frames = T
    perf.total_s = time.perf_counter() - start
    perf.gpu_ms = {k: float(np.mean(v)) for k, v in player.gpu_ms.items()}
    return perf


# -- command line -------------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bundle", help="avatar bundle folder (pdgs-export output, docs/bundle-format.md)")
    speech = parser.add_mutually_exclusive_group(required=True)
    speech.add_argument("--audio", help="speech to say: WAV, FLAC or any file ffmpeg reads")
    speech.add_argument("--live", nargs="?", const="mic", metavar="-",
                        help="speak as the speech arrives: from the microphone, or with `--live -` raw 16 kHz "
                             "mono s16le PCM on stdin (docs/live.md); to --out, --frames or --window")
    text = parser.add_mutually_exclusive_group()
    text.add_argument("--transcript", help="what is said, a text file: phonemes by forced alignment "
                      "(default: by speech recognition); with --live, aligned as the speech comes")
    text.add_argument("--textgrid", help="Praat TextGrid with a phone tier: phonemes as given")
    out = parser.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", help=f"write an mp4 (H.264 + the speech as AAC), {FPS} fps")
    out.add_argument("--frames", metavar="DIR", help="write one PNG per 40 ms frame into DIR")
    out.add_argument("--window", action="store_true", help="play in a window, in real time, with sound")
    out.add_argument("--web", metavar="DIR", help="write a static web page into DIR that plays it in the browser "
                     "(WebGPU; any static file server; docs/player.md)")
    parser.add_argument("--asr", choices=("whisper", "pocketsphinx"), default=None,
                        help="speech recognition without --transcript: whisper (default when installed) or "
                             "pocketsphinx; pocketsphinx aligns the phones to the words")
    parser.add_argument("--asr-model", metavar="DIR", help="a faster-whisper model folder instead of the packaged "
                        "tiny.en")
    parser.add_argument("--pose", choices=("loop", "still"), default="loop",
                        help="head motion: the training track back and forth (loop), or the reference pose (still)")
    parser.add_argument("--phone-delay", type=float, metavar="S", default=None,
                        help="--live: how far behind the newest sample a recognised phone is final (default "
                             "0.1 s; a word aligned to --transcript 0.2 s; shorter: less latency, noisier phones)")
    parser.add_argument("--profile", action="store_true", help="print the time per stage on stderr")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _output(args):
    from pdgs.player.output import FramesOutput, Mp4Output

    if args.window:
        return "window"
    if args.frames:
        return lambda bundle: FramesOutput(args.frames)
    return lambda bundle: Mp4Output(args.out, bundle.camera.width, bundle.camera.height, FPS, args.audio)


def _live_output(args):
    from pdgs.player.output import FramesOutput, LiveMp4Output

    if args.window:
        from pdgs.player.window import check_display

        check_display()  # before any work
        return "window"
    if args.frames:
        return lambda bundle: FramesOutput(args.frames)
    return lambda bundle: LiveMp4Output(args.out, bundle.camera.width, bundle.camera.height, FPS)


def run(args: argparse.Namespace) -> int:
    """Play as the parsed arguments say; 0 on success, 2 with one line on stderr on failure."""

    if args.live is not None:
        return exit_code_of("pdgs-play", lambda: _run_live(args))
    if args.web:
        return exit_code_of("pdgs-play", _run_web, args)

    def go():
        perf = play(args.bundle, args.audio, _output(args), args.transcript, args.textgrid, args.pose,
                    timing=args.profile, progress=not args.quiet, asr=args.asr, asr_model=args.asr_model)
        if args.profile:
            print(perf.table(), file=sys.stderr)
        if not args.window:
            print(args.out or args.frames)

    return exit_code_of("pdgs-play", go)


def _run_web(args: argparse.Namespace) -> None:
    from pdgs.player.web_page import write_page

    if args.profile:
        raise PdgsError("--web writes a page: the browser measures its own render times (?bench=K, docs/player.md)")
    print(write_page(args.bundle, args.audio, args.web, args.transcript, args.textgrid, args.pose, args.asr,
                     args.asr_model))


def _run_live(args: argparse.Namespace) -> None:
    from pdgs.player.live_play import live_play

    if args.web:
        raise PdgsError("--web writes the page of one utterance (--audio); live in the browser is pdgs-serve "
                        "(docs/live.md)")
    if args.live not in ("-", "mic"):
        raise PdgsError(f"--live takes '-' (PCM on stdin) or nothing (the microphone), got {args.live!r}")
    if args.textgrid:
        raise PdgsError("--live finds the phones as the speech comes: no --textgrid (a --transcript is aligned live)")
    text = None
    if args.transcript:
        from pdgs.phonemes.g2p import normalize_words
        from pdgs.player.speech import read_transcript

        text = read_transcript(args.transcript)
        if not normalize_words(text):
            raise PdgsError(f"--transcript {args.transcript}: no words in it")
    if args.phone_delay is not None and not 0.0 <= args.phone_delay <= 2.0:
        raise PdgsError(f"--phone-delay must be between 0 and 2 s, got {args.phone_delay}")
    perf = live_play(args.bundle, args.live, _live_output(args), args.pose, commit_delay_s=args.phone_delay,
                     text=text)
    lat = perf.extra["latency_ms"]
    if "behind_own_audio" in lat:
        print(f"pdgs-play: live: {perf.frames} frames, lips behind the speech p50 "
              f"{lat['behind_own_audio']['p50']:.0f} ms, p95 {lat['behind_own_audio']['p95']:.0f} ms "
              f"(lookahead {lat['lookahead_ms']:.0f} ms, phones {lat['phones_commit_ms']:.0f} ms); "
              f"{lat['rest_frames']} rest frames", file=sys.stderr)
    if args.profile:
        print(perf.table(), file=sys.stderr)
    if not args.window:
        print(args.out or args.frames)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="pdgs-play", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))
