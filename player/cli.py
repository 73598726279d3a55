"""`pdgs-play`: the player's command line.

    pdgs-play SCENE.ply --camera CAMERA.json --out FRAME.png     render any 3DGS PLY headless
    pdgs-play SCENE.ply --orbit N --out DIR_OR.mp4               a turntable around it
"""

from __future__ import annotations

import argparse

from . import render_cli


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="pdgs-play", description=__doc__.splitlines()[0],
                                     epilog=__doc__.split("\n", 2)[2], formatter_class=argparse.RawTextHelpFormatter)
    render_cli.add_arguments(parser)
    return render_cli.run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
