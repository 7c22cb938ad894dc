"""Trays side by side (issue 13, a known gap): `--roi auto` on a 200-cell tray with halves of two more trays beside
it, as on a nursery bench or a belt of trays one after another, a few px to a few pitches apart.

Every figure here is on **rendered** pictures, composed: each tray rendered alone to its outline (no background), the
one under the camera pasted in the middle of a grey canvas, the halves of another on either side (across or along the
tray), `gap_px` of canvas between them; 1000 px across the tray, so a pitch is about 49 px. Per tray: the share of
its cells classified right (shipped classifier, evidence rule, review), whether the review held it, or the refusal.
`wrong_not_held` counts the trays with under 98 % of their cells right that the review did not hold: wrong decisions
the machine would act on. The finder models the background from the picture's border, which the neighbours run
through; docs/vision.md says what this bench found. No real photograph is used.
"""

from __future__ import annotations

import numpy as np

SEED = 200
GAPS_PX = (4, 20, 60)
MATERIALS = ("white_foam", "black_plastic", "grey_plastic")
RIGHT_MIN = 0.98


def run(quick: bool = False) -> dict:
    from classifier.errors import RoiError
    from classifier.pipeline import analyse_tray, cnn_classifier
    from core.config import load_config
    from core.tray import parse_tray_spec

    config = load_config()
    cnn = cnn_classifier(None, config.classifier)
    spec = parse_tray_spec("200")
    figures = {}
    for gap_px in GAPS_PX[-1:] if quick else GAPS_PX:
        for across in (True, False):
            trays = []
            for number, material in enumerate(MATERIALS[:1] if quick else MATERIALS):
                canvas, truth = side_by_side_scene(spec, material, number, gap_px, across)
                try:
                    analysis = analyse_tray(canvas, spec, roi="auto", method="cnn", cnn=cnn, config=config.classifier)
                except RoiError as refused:
                    trays.append({"material": material, "refused": str(refused)})
                    continue
                right = float(np.mean([c.cls == t for c, t in zip(analysis.cells, truth, strict=True)]))
                trays.append({"material": material, "right": round(right, 3), "held": analysis.review.needed})
            figures[f"gap_{gap_px}px_{'across' if across else 'along'}"] = {
                "trays": trays,
                "right": sum(1 for t in trays if t.get("right", 0) >= RIGHT_MIN),
                "refused": sum(1 for t in trays if "refused" in t),
                "held": sum(1 for t in trays if t.get("held")),
                "wrong_not_held": sum(1 for t in trays if "right" in t and t["right"] < RIGHT_MIN and not t["held"]),
            }
    return {"rendered": True, "composed": True, **figures}


def side_by_side_scene(spec, material: str, number: int, gap_px: int, across: bool) -> tuple[np.ndarray, list[str]]:
    """The canvas, and the true classes of the tray in its middle."""
    from scene import SceneParams, random_truth, render_tray

    rng = np.random.default_rng(SEED + number)
    params = SceneParams(material=material, tray_px=1000.0, margin_frac=0.0, background="belt_grey")
    middle = render_tray(spec, random_truth(spec, rng), params, seed=number)
    other = render_tray(spec, random_truth(spec, rng), params, seed=number + 10).image
    image = middle.image
    if not across:  # along: the neighbours above and below
        image, other = image.transpose(1, 0, 2), other.transpose(1, 0, 2)
    height, width = image.shape[:2]
    half = width // 2
    canvas = np.full((height + 200, 2 * width + 2 * gap_px, 3), 90, np.uint8)
    left = width - half + gap_px
    canvas[100:100 + height, :width - half] = other[:, half:]
    canvas[100:100 + height, left:left + width] = image
    canvas[100:100 + height, left + width + gap_px:left + width + gap_px + half] = other[:, :half]
    if not across:
        canvas = np.ascontiguousarray(canvas.transpose(1, 0, 2))
    return canvas, [t.cls for t in middle.truth]
