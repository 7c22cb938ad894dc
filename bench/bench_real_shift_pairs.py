"""The real photographs under two camera shifts at once (issue 13): a nursery's camera rarely differs from the ones that
took `shared/data/real` in one way only. Every pair of `bench_real_shifts`' shifts (smaller and harder JPEG, a colour
cast and glare, a hue turn and a region drawn tight, ...) is applied in turn, and each labelled tray goes through the
whole pipeline with the shipped classifier, scored as `bench_real_shifts` scores it.

Every figure here is on **real photographs, perturbed** (PlantCV / Donald Danforth Plant Science Center: CC BY 4.0, MIT
and MPL-2.0; each folder's SOURCE.md gives the attribution); none of them chose or trained a model or set a threshold.
`wrong_decision_acted_on` counts the cull decisions that are wrong (a seedling culled, a bad cell kept) and that the
machine would act on blindly: confident, on a tray not held for review. The shifts are fixed (noise seeded).
"""

from __future__ import annotations

import itertools

from bench.bench_real_shifts import SHIFTS, analyse_shifted, no_photographs, real_trays, score_counts

# Pairs of one family are no new camera (two scalings compound to cells under the pipeline's floor; two regions or two
# turns are one larger error, which bench_real_shifts already varies).
_FAMILIES = {"half_size": "size", "quarter_size": "size", "turned_2deg": "turn", "turned_5deg": "turn",
             "region_3pct_loose": "region", "region_8pct_loose": "region", "region_3pct_tight": "region",
             "region_moved_4pct": "region", "hue_+8": "hue", "hue_-8": "hue", "saturation_x0.5": "saturation",
             "saturation_x1.5": "saturation", "darker_gamma_1.6": "gamma", "brighter_gamma_0.6": "gamma",
             "warm_cast": "cast", "cool_cast": "cast"}
QUICK_EVERY = 8
WORST_LISTED = 8


def pairs(quick: bool = False) -> list[tuple[str, str]]:
    names = [name for name in SHIFTS if name != "as_taken"]
    every = [(a, b) for a, b in itertools.combinations(names, 2) if _FAMILIES.get(a, a) != _FAMILIES.get(b, b)]
    return every[::QUICK_EVERY] if quick else every


def run(quick: bool = False) -> dict:
    from classifier.errors import ImageError, RoiError
    from classifier.photo_score import score_photographs

    real = real_trays()
    if real is None:
        return no_photographs()
    trays, images, config, cnn = real.trays, real.images, real.config, real.cnn
    totals = dict.fromkeys(("clear", "right", "cull_right", "wrong_decision_acted_on", "refused", "trays_for_review"), 0)
    per_pair, acted = [], []
    for first, second in pairs(quick):
        def analyse(tray, first=first, second=second):
            image, roi = SHIFTS[second](*SHIFTS[first](images[id(tray)], tray.roi))
            return analyse_shifted(image, roi, tray, config, cnn)

        score = score_photographs(trays, analyse, config.cull.confidence_min, (RoiError, ImageError))
        for key, value in score_counts(score).items():
            totals[key] += value
        name = f"{first}+{second}"
        per_pair.append((round(100.0 * score.right / max(score.clear, 1), 1), name))
        acted += [f"{name}: {w['tray']} ({w['row']},{w['col']}) {w['true']}->{w['predicted']} p {w['confidence']:.2f}"
                  for w in score.wrong if w["acted_on"] and (w["true"] == "healthy") != (w["predicted"] == "healthy")]
    trials = max(totals["clear"], 1)
    return {**real.figures(), "pairs": len(per_pair),
            **{"clear_cell_trials" if key == "clear" else key: value for key, value in totals.items()},
            "3class_pct": round(100.0 * totals["right"] / trials, 2),
            "cull_decision_pct": round(100.0 * totals["cull_right"] / trials, 2),
            "worst_pairs_3class_pct": [f"{name} {pct}" for pct, name in sorted(per_pair)[:WORST_LISTED]],
            "wrong_decisions_acted_on": acted}
