"""`pdgs-play`: the player's command line.

    pdgs-play BUNDLE --audio SPEECH.wav --out OUT.mp4            make an avatar bundle speak
    pdgs-play BUNDLE --audio SPEECH.wav --frames DIR | --window  ... to PNGs, or live with sound
    pdgs-play BUNDLE --audio SPEECH.wav --web DIR                 ... a static page that plays it (WebGPU)
    pdgs-play BUNDLE --live - --out OUT.mp4 < speech.s16le        as the speech arrives (or the microphone)
    pdgs-play SCENE.ply --camera CAMERA.json --out FRAME.png     render any 3DGS PLY headless
    pdgs-play SCENE.ply --orbit N --out DIR_OR.mp4               a turntable around it

`pdgs-play BUNDLE --help` lists the bundle mode's options.
"""

from __future__ import annotations

import argparse

from pdgs.player import play, render_cli


def _bundle_mode(argv: list[str]) -> bool:
    """A positional that is a bundle folder, or --audio given: bundle mode; otherwise a PLY scene."""
    from pdgs.bundle_format import is_bundle

    if any(a in ("--audio", "--live") or a.startswith(("--audio=", "--live=")) for a in argv):
        return True
    return any(not a.startswith("-") and is_bundle(a) for a in argv)


def main(argv=None) -> int:
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="pdgs-play", description=__doc__.splitlines()[0],
                                     epilog=__doc__.split("\n", 2)[2], formatter_class=argparse.RawTextHelpFormatter)
    if _bundle_mode(argv):
        play.add_arguments(parser)
        return play.run(parser.parse_args(argv))
    render_cli.add_arguments(parser)
    return render_cli.run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
