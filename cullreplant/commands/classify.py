"""`cullreplant classify IMAGE`: classify the cells of one tray image (the dashboard's picture test, from a shell)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from core.errors import UserError
from cullreplant.commands.common import add_config_option, config_from

_LETTERS = {"empty": "E", "weak": "W", "healthy": "H"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", metavar="IMAGE", help="image file, folder (first image), camera index, RTSP/MJPEG or snapshot URL")
    parser.add_argument("--tray", metavar="SPEC", help="preset hole count or ROWSxCOLS (default: tray.spec of the configuration)")
    parser.add_argument(
        "--tray-mm", metavar="WxH", help="outer size of the tray in mm (default: tray.outer_x_mm x tray.outer_y_mm for a "
        "preset or the configured grid; another ROWSxCOLS grid takes the region's own aspect, no rim)"
    )
    parser.add_argument("--rim-mm", type=float, metavar="MM", help="outer edge to first cell wall (default: tray.rim_mm)")
    parser.add_argument(
        "--roi", metavar="ROI", help="auto, full, x0,y0,x1,y1 or x,y,x,y,x,y,x,y (TL TR BR BL) (default: camera.roi)"
    )
    parser.add_argument("--method", choices=("threshold", "cnn"), help="classifier (default: classifier.method)")
    parser.add_argument("--model", metavar="PATH", help="CNN checkpoint (.pt) or ensemble manifest (.json) to use "
                        "(default: classifier.model_path); implies --method cnn")
    parser.add_argument("--weak-mm2", type=float, metavar="MM2", help="leaf area below which a cell is empty")
    parser.add_argument("--healthy-mm2", type=float, metavar="MM2", help="leaf area from which a seedling is healthy")
    parser.add_argument("--json", action="store_true", help="print the analysis as JSON")
    parser.add_argument("--overlay", metavar="OUT.png", help="write the rectified tray with each cell's box and leaf area")
    parser.add_argument("--overlay-source", action="store_true", help="draw the overlay on the original photograph instead")
    parser.add_argument("--bubbles", metavar="OUT.png", help="write the leaf-area bubble chart")
    parser.add_argument("--timeout", type=float, metavar="S", help="camera/URL timeout (default: camera.timeout_s)")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    from core.typedconfig import build

    config = config_from(args)
    overrides = {}
    if args.weak_mm2 is not None:
        overrides["weak_area_mm2"] = args.weak_mm2
    if args.healthy_mm2 is not None:
        overrides["healthy_area_mm2"] = args.healthy_mm2
    if args.model is not None:
        if not Path(args.model).is_file():
            raise UserError(f"--model {args.model}: no such checkpoint (train one with `cullreplant train`)")
        if args.method == "threshold":
            raise UserError("--model names a CNN: it cannot go with --method threshold")
        overrides["model_path"] = str(Path(args.model).resolve())
        args.method = "cnn"
    classifier_config = build(type(config.classifier), overrides, prefix="classifier.", base=config.classifier)
    if args.tray_mm or args.tray:
        _tray_spec(args, config, None)  # a bad --tray or --tray-mm is refused before the camera is opened
    for option, path in (("--overlay", args.overlay), ("--bubbles", args.bubbles)):
        if path and Path(path).suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp"):
            raise UserError(f"{option} {path}: give a .png (or .jpg) file name")

    import cv2

    from classifier.lens import undistorter
    from classifier.overlay import bubble_chart, draw_overlay
    from classifier.pipeline import analyse_tray
    from classifier.sources import open_source

    source = open_source(args.image, timeout_s=args.timeout or config.camera.timeout_s,
                         correct=undistorter(config.camera.lens))
    try:
        frame = source.read()
    finally:
        source.close()
    spec = _tray_spec(args, config, frame.image_bgr.shape)
    analysis = analyse_tray(
        frame.image_bgr,
        spec,
        roi=args.roi or config.camera.roi,
        method=args.method or classifier_config.method,
        config=classifier_config,
        source=args.image,
    )
    culled = tuple(config.cull.classes)
    if args.overlay:
        picture = draw_overlay(analysis, culled=culled, source_bgr=frame.image_bgr if args.overlay_source else None)
        _write(cv2, args.overlay, picture, "--overlay")
    if args.bubbles:
        _write(cv2, args.bubbles, bubble_chart(analysis, culled=culled), "--bubbles")
    if args.json:
        json.dump(analysis.to_dict(), sys.stdout, indent=1)
        print()
        return 0
    _print_summary(analysis, culled)
    return 0


def _tray_spec(args: argparse.Namespace, config, image_shape):
    from classifier.photo_spec import picture_spec

    outer = None
    if args.tray_mm:
        try:
            outer = tuple(float(v) for v in args.tray_mm.lower().replace("×", "x").split("x"))
        except ValueError:
            outer = ()
        if len(outer) != 2:
            raise UserError(f"--tray-mm {args.tray_mm!r}: expected WIDTHxHEIGHT in mm, e.g. 540x280") from None
    return picture_spec(args.tray, config.tray, args.roi or config.camera.roi, image_shape=image_shape, outer_mm=outer,
                        rim_mm=args.rim_mm)


def _write(cv2, path: str, picture, option: str) -> None:
    try:
        ok = cv2.imwrite(path, picture)
    except cv2.error:
        ok = False
    if not ok:
        raise UserError(f"{option} {path}: cannot write the image (does the folder exist?)")


def _print_summary(analysis, culled: tuple[str, ...]) -> None:
    spec = analysis.spec
    counts = {name: 0 for name in _LETTERS}
    for cell in analysis.cells:
        counts[cell.cls] = counts.get(cell.cls, 0) + 1
    print(
        f"tray {spec.name} ({spec.rows}x{spec.cols}), roi {analysis.roi_mode}, method {analysis.method}, "
        f"{analysis.mm_per_px:.3f} mm/px, {analysis.timing_ms['total']:.0f} ms"
    )
    print("row" + "".join(f"{c:>3}" for c in range(1, spec.cols + 1)))
    for row in range(1, spec.rows + 1):
        print(f"{row:>3}" + "".join(f"{_LETTERS.get(analysis.cell(row, c).cls, '?'):>3}" for c in range(1, spec.cols + 1)))
    to_cull = [f"({c.row},{c.col})" for c in analysis.cells if c.cls in culled]
    summary = ", ".join(f"{n} {name}" for name, n in counts.items())
    print(f"{summary}; cull {len(to_cull)}: {' '.join(to_cull) or '-'}")
    overruled = sum(1 for c in analysis.cells if c.overruled)
    doubted = sum(1 for c in analysis.cells if c.doubt)
    if overruled or doubted:
        print(f"evidence rule: {overruled} overruled, {doubted} in doubt (see --json)")
    if analysis.roi_refined:
        print(f"roi: {analysis.roi_refined}")
    if analysis.grid_mode != "fitted":
        print(f"grid: {analysis.grid_mode} ({analysis.grid_reason})")
    if analysis.review.needed:
        print(f"review needed: {analysis.review.reason}")
