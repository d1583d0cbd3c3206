"""The ``coopmanip`` command line.

Each sub-command lives in a small function; heavy modules are imported only by the command that
needs them. A user's mistake exits with code 2 and a one-line message, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from coopmanip.errors import CoopManipError


def _render_scene(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from coopmanip.render import render_still

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise CoopManipError(f"OUT must be a .png file, got {str(out)!r}")
    render_still(args.preset, out, width=args.width, height=args.height,
                 camera=args.camera, settle_s=args.settle)
    print(f"wrote {out}")
    return 0


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coopmanip",
        description="Cooperative mobile manipulation teams in MuJoCo (see README.md).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("render-scene", help="render a still of a preset scene to a PNG")
    p.add_argument("preset", help="preset scene name (e.g. paper-real)")
    p.add_argument("out", help="output .png file")
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--camera", default="team", help="camera name (default: team)")
    p.add_argument("--settle", type=float, default=0.0,
                   help="simulate this long [s] under a joint hold before rendering")
    p.set_defaults(func=_render_scene)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except CoopManipError as exc:
        print(f"coopmanip {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
