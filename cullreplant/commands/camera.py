"""`cullreplant camera calibrate PICTURE...`: the camera's lens from chessboard photographs, as a `[camera.lens]` table.

A wide-angle lens over the conveyor bends the tray's walls more than the grid fit follows (docs/vision.md, "Lens
distortion"). Print a chessboard, lay it where the trays pass, photograph it with the machine's camera at the size the
host will get, in 10-20 poses (tilted, turned, in the middle and in the corners of the picture), and give the
photographs here. The table it prints goes into the machine's TOML: the host and `cullreplant classify` then undistort
every frame.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from core.errors import UserError

DEFAULT_BOARD = "9x6"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    calibrate = sub.add_parser("calibrate", help="the lens calibration from chessboard photographs, as a [camera.lens] table")
    calibrate.add_argument("pictures", nargs="+", metavar="PICTURE",
                           help="photographs of the chessboard (files, or folders of them), all of one size")
    calibrate.add_argument("--board", default=DEFAULT_BOARD, metavar="COLSxROWS",
                           help=f"inner corners of the board, where four squares meet (default {DEFAULT_BOARD}: a board of "
                                "10 x 7 squares)")
    calibrate.add_argument("--square-mm", type=float, default=25.0, metavar="MM",
                           help="side of one square (default 25; it sets no figure but the board's poses)")
    calibrate.add_argument("--out", metavar="FILE.toml", help="also write the table to this file")


def run(args: argparse.Namespace) -> int:
    from classifier.images import IMAGE_SUFFIXES, folder_images, read_image
    from classifier.lens import calibrate, lens_table

    corners = _board(args.board)
    if not args.square_mm > 0:
        raise UserError(f"--square-mm {args.square_mm:g}: must be above 0")
    paths = []
    for given in args.pictures:
        path = Path(given)
        if path.is_dir():
            inside = folder_images(path)
            if not inside:
                raise UserError(f"{path}: no pictures in this folder ({', '.join(IMAGE_SUFFIXES)})")
            paths.extend(inside)
        else:
            paths.append(path)
    pictures = {str(path): read_image(path) for path in paths}
    result = calibrate(pictures, corners, args.square_mm)
    table = lens_table(result.lens, f"cullreplant camera calibrate: {result.summary()}")
    print(table, end="")
    if args.out:
        try:
            Path(args.out).write_text(table)
        except OSError as exc:
            raise UserError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None
    print(result.summary(), file=sys.stderr)
    for warning in result.warnings():
        print(f"warning: {warning}", file=sys.stderr)
    return 0


def _board(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match or min(int(match[1]), int(match[2])) < 2:
        raise UserError(f"--board {text!r}: give the inner corners as COLSxROWS, each 2 or more (e.g. 9x6 for a board of "
                        "10 x 7 squares)")
    return int(match[1]), int(match[2])
