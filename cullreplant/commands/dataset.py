"""`cullreplant dataset scenes|photos|records`: build an image-folder data set of cells, split by tray.

scenes: rendered bench trays labelled by their exact truth (every preset, both materials, growth
stages and leaf crossing; what the shipped model is trained on). photos: a folder of tray
photographs split into cells, labelled by a person where a labels.json names the cells' classes
(the others of such a tray left out), else by the leaf-area rule, each label stored with its leaf
area in manifest.csv for review. records: every cell the operator corrected on the dashboard, cut
from the stored picture of its tray.
"""

from __future__ import annotations

import argparse

from core.config import CLASSES
from core.errors import UserError
from cullreplant.commands.common import add_config_option, config_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="source", metavar="SOURCE", required=True)
    scenes = sub.add_parser("scenes", help="rendered bench scenes with ground truth")
    scenes.add_argument("out", metavar="OUT", help="new folder: OUT/{train,val,test}/<class>/*.png + manifest.csv")
    scenes.add_argument("--trays", type=int, default=240, help="rendered trays (presets in turn, both materials)")
    scenes.add_argument("--seed", type=int, default=0, help="seed of the whole set; a held-out set needs one never trained on")
    scenes.add_argument("--presets", default="", help="comma list of hole counts (default: every preset)")
    scenes.add_argument("--cell-px", default="48,420", metavar="MIN,MAX", help="cell pitch range in the photographs, px")
    scenes.add_argument("--hold-out", default="", metavar="LOOKS",
                        help="comma list of AXIS=VALUE looks (scene.looks) never drawn, e.g. substrate=coco")
    scenes.add_argument("--show", default="", metavar="LOOKS",
                        help="comma list of looks the trays show in turn (a held-out test set: same list as --hold-out)")
    _common(scenes, val=0.1, test=0.1)
    photos = sub.add_parser("photos", help="a folder of tray photographs: labels.json classes, else the leaf-area rule")
    photos.add_argument("folder", metavar="DIR", help="photographs (with labels.json files naming their trays, or --tray)")
    photos.add_argument("out", metavar="OUT", help="new folder: OUT/{train,val,test}/<class>/*.png + manifest.csv")
    photos.add_argument("--tray", metavar="SPEC", help="tray of every photograph without a labels.json (preset or ROWSxCOLS)")
    photos.add_argument("--roi", default="auto", help="auto, full, x0,y0,x1,y1 or 8 corner numbers (default auto)")
    photos.add_argument("--seed", type=int, default=0, help="seed of the split")
    _common(photos, val=0.15, test=0.0)
    records = sub.add_parser("records", help="the operator's corrected cells from the host's records")
    records.add_argument("--db", required=True, metavar="FILE", help="the host's records (host.db_path)")
    records.add_argument("out", metavar="OUT", help="new folder: OUT/train/<class>/*.png + manifest.csv")
    records.add_argument("--max-px", type=int, default=128, help="cells larger than this are stored shrunk to it (default 128)")
    records.add_argument("--no-progress", action="store_true")
    add_config_option(records)


def _common(parser: argparse.ArgumentParser, *, val: float, test: float) -> None:
    parser.add_argument("--val-fraction", type=float, default=val, help=f"share of trays for validation (default {val:g})")
    parser.add_argument("--test-fraction", type=float, default=test, help=f"share of trays for the test split (default {test:g})")
    parser.add_argument("--max-px", type=int, default=128, help="cells larger than this are stored shrunk to it (default 128)")
    parser.add_argument("--no-progress", action="store_true")
    add_config_option(parser)


def _pair(text: str, what: str) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"{what}: expected MIN,MAX, got {text!r}") from None
    if not 8 <= low <= high:
        raise UserError(f"{what}: need 8 <= MIN <= MAX, got {text!r}")
    return low, high


def run(args: argparse.Namespace) -> int:
    from classifier.cnn.datasets import SceneRecipe, build_photo_dataset, build_records_dataset, build_scene_dataset
    from core.tray import PRESETS

    config = config_from(args)
    if args.max_px < 16:
        raise UserError("--max-px must be at least 16")
    progress = lambda it: it  # noqa: E731
    if not args.no_progress:
        from tqdm import tqdm

        progress = lambda it: tqdm(it, desc="trays", unit="tray", mininterval=1.0)  # noqa: E731
    if args.source == "records":
        summary = build_records_dataset(args.db, args.out, max_px=args.max_px, config=config.classifier, progress=progress)
        print(f"wrote {summary['images']} corrected cells from {summary['trays']} trays to {args.out}")
        return 0
    fractions = dict(val_fraction=args.val_fraction, test_fraction=args.test_fraction)
    if args.source == "scenes":
        presets = tuple(sorted(PRESETS))
        if args.presets:
            try:
                presets = tuple(int(p) for p in args.presets.split(","))
            except ValueError:
                raise UserError(f"--presets {args.presets!r}: expected hole counts like 21,50,200") from None
            unknown = [p for p in presets if p not in PRESETS]
            if unknown:
                raise UserError(f"--presets: no preset with {unknown[0]} holes; presets are {', '.join(map(str, sorted(PRESETS)))}")
        from scene.looks import parse_looks

        recipe = SceneRecipe(presets=presets, cell_px=_pair(args.cell_px, "--cell-px"),
                             hold_out=parse_looks(args.hold_out), show=parse_looks(args.show))
        summary = build_scene_dataset(args.out, trays=args.trays, seed=args.seed, max_px=args.max_px, recipe=recipe,
                                      config=config.classifier, progress=progress, **fractions)
    else:
        from classifier.photo_spec import picture_spec

        spec = picture_spec(args.tray, config.tray, args.roi or "auto") if args.tray else None
        summary = build_photo_dataset(args.folder, args.out, spec=spec, roi=args.roi, seed=args.seed, max_px=args.max_px,
                                      config=config.classifier, progress=progress, **fractions)
    print(f"wrote {summary['images']} cell images from {summary['trays']} trays to {args.out}")
    for skipped in summary.get("skipped_trays", []):
        print(f"  skipped {skipped}")
    for split, counts in summary["images_per_split_and_class"].items():
        if counts:
            per_class = ", ".join(f"{c} {counts.get(c, 0)}" for c in CLASSES)
            print(f"  {split:5} {summary['trays_per_split'][split]:4} trays: {per_class}")
    print(f"  review the labels in {args.out}/manifest.csv" if args.source == "photos" else f"  details in {args.out}/dataset.json")
    return 0
