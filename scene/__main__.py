"""Preview a rendered tray: `python -m scene --tray 50 --seed 3 --out /tmp/x.png [--material black_plastic]`.

For people looking at what the classifier is trained on; `--overlay` draws the truth (outer corners,
cell centres, class letters) on top, `--json` writes the truth next to the image.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from core.config import CLASSES
from core.errors import UserError

CLASS_COLOURS = {"empty": (200, 200, 200), "weak": (0, 0, 255), "healthy": (0, 220, 0)}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m scene", description="Render one bench-scene tray photograph.")
    parser.add_argument("--tray", default="50", help="preset hole count or ROWSxCOLS (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the truth and the render (default 0)")
    parser.add_argument("--out", required=True, help="output image (.png or .jpg)")
    parser.add_argument("--material", choices=("white_foam", "black_plastic", "grey_plastic"),
                        help="tray material (default black_plastic)")
    parser.add_argument("--look", default="", metavar="LOOKS",
                        help="comma list of AXIS=VALUE looks (scene.looks), e.g. leaf_colour=pale_yellow_green,substrate=coco")
    parser.add_argument("--species", help="crop (default: drawn from the seed)")
    parser.add_argument("--stage", type=float, help="age of the seedlings in days (default: drawn, 8..30)")
    parser.add_argument("--tray-px", type=float, help="tray length in pixels (default 2548)")
    parser.add_argument("--random-view", action="store_true", help="random camera, light and sensor (domain randomisation)")
    parser.add_argument("--clean", action="store_true", help="straight top view without blur, noise or compression")
    parser.add_argument("--crossing-rate", type=float, default=0.05, help="share of healthy seedlings reaching into a neighbour")
    parser.add_argument("--overlay", action="store_true", help="draw the truth on the image")
    parser.add_argument("--json", action="store_true", help="write the truth as OUT.json")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except UserError as exc:
        print(f"scene: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from core.tray import parse_tray_spec
    from scene import SceneParams, random_params, random_truth, render_tray
    from scene.looks import look_overrides, parse_looks

    spec = parse_tray_spec(args.tray)
    rng = np.random.default_rng(args.seed)
    chosen = dict(name.split("=") for name in parse_looks(args.look))
    truth_looks, param_looks = look_overrides(chosen, np.random.default_rng([args.seed, 1]))
    truth_kwargs = {"crossing_rate": args.crossing_rate, **truth_looks}
    if args.species:
        truth_kwargs["species"] = args.species
    if args.stage is not None:
        truth_kwargs["stage_days"] = args.stage
    truth = random_truth(spec, rng, **truth_kwargs)
    fixed = dict(param_looks)
    if args.material:
        fixed["material"] = args.material
    if args.tray_px:
        fixed["tray_px"] = args.tray_px
    if args.random_view:
        params = random_params(rng, **fixed)
    elif args.clean:
        params = SceneParams.clean(**fixed)
    else:
        params = SceneParams(**fixed)
    started = time.perf_counter()
    scene = render_tray(spec, truth, params, seed=args.seed)
    elapsed_ms = (time.perf_counter() - started) * 1000
    image = scene.image.copy()
    if args.overlay:
        corners = scene.tray_corners_px.round().astype(int)
        cv2.polylines(image, [corners.reshape(-1, 1, 2)], True, (255, 0, 255), 2)
        for index, cell in enumerate(scene.truth):
            x, y = scene.cell_centres_px[index].round().astype(int)
            colour = CLASS_COLOURS[cell.cls]
            cv2.drawMarker(image, (int(x), int(y)), colour, cv2.MARKER_CROSS, 12, 2)
            label = cell.cls[0].upper() + ("x" if scene.neighbour_crossing[index] else "")
            cv2.putText(image, label, (int(x) + 6, int(y) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.8, colour, 2)
    out = Path(args.out)
    if not cv2.imwrite(str(out), image):
        raise UserError(f"cannot write {out} (unknown image extension or unwritable folder)")
    if args.json:
        out.with_suffix(".json").write_text(json.dumps(scene.to_dict(), indent=1))
    counts = {cls: sum(1 for c in scene.truth if c.cls == cls) for cls in CLASSES}
    print(
        f"{out}: tray {spec.name} {params.material}, {image.shape[1]}x{image.shape[0]} px, "
        f"{counts['healthy']} healthy / {counts['weak']} weak / {counts['empty']} empty, "
        f"{scene.truth[0].species}, rendered in {elapsed_ms:.0f} ms"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
