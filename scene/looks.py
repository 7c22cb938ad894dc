"""Looks as data: the axes along which a nursery's trays differ from ours, each with its named values.

A rendered tray shows one value of every axis (its leaf colour band, leaf shape, substrate and tray
material). Training draws them at random (domain randomisation); the honest robustness test holds
some values out of training altogether (`hold_out`) and renders test trays that each show one of
them (`show`), so every held-out look is scored on pictures the network has never seen anything
like. A look is only overrides: of `random_truth`'s options (`truth`) and of the photograph's
`SceneParams` (`params`, a (low, high) pair drawn uniformly); everything else stays random.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from scene.params import SceneError


@dataclass(frozen=True)
class Look:
    truth: Mapping[str, object] = field(default_factory=dict)
    params: Mapping[str, object] = field(default_factory=dict)

    def draw_params(self, rng: np.random.Generator) -> dict:
        return {k: float(rng.uniform(*v)) if isinstance(v, tuple) else v for k, v in self.params.items()}


LOOKS: dict[str, dict[str, Look]] = {
    "leaf_colour": {
        "species": Look(),
        "pale_yellow_green": Look(truth={"leaf_colour": "pale_yellow_green"}),
        "yellow_green": Look(truth={"leaf_colour": "yellow_green"}),
        "mid_green": Look(truth={"leaf_colour": "mid_green"}),
        "dark_green": Look(truth={"leaf_colour": "dark_green"}),
        "glaucous_blue_green": Look(truth={"leaf_colour": "glaucous_blue_green"}),
    },
    "leaf_shape": {
        "species": Look(),
        "round": Look(truth={"leaf_shape": "round"}),
        "lobed": Look(truth={"leaf_shape": "lobed"}),
        "elongated": Look(truth={"leaf_shape": "linear"}),
    },
    "substrate": {
        "peat": Look(params={"substrate": "peat"}),
        "dark_peat": Look(params={"substrate": "peat", "peat_tone": (0.32, 0.55)}),
        "coco": Look(params={"substrate": "coco", "peat_tone": (0.75, 1.2)}),
        "perlite_rich": Look(params={"substrate": "peat", "grit_cover": (2.2, 3.8), "grit_pale": (0.4, 1.0)}),
    },
    "tray_material": {
        "white_foam": Look(params={"material": "white_foam"}),
        "stained_foam": Look(params={"material": "white_foam", "stain": (0.1, 0.45)}),
        "black_plastic": Look(params={"material": "black_plastic"}),
        "grey_plastic": Look(params={"material": "grey_plastic"}),
    },
}
AXES = tuple(LOOKS)


def parse_looks(items: Iterable[str] | str) -> tuple[str, ...]:
    """'axis=value' names (a comma list or an iterable), checked against LOOKS; returned in a stable order."""
    if isinstance(items, str):
        items = [part for part in items.split(",") if part.strip()]
    names = []
    for item in items:
        axis, sep, value = item.strip().partition("=")
        if not sep or axis not in LOOKS:
            raise SceneError(f"look {item!r}: expected AXIS=VALUE with AXIS one of {', '.join(AXES)}")
        if value not in LOOKS[axis]:
            raise SceneError(f"look {item!r}: {axis} is one of {', '.join(LOOKS[axis])}")
        names.append(f"{axis}={value}")
    return tuple(dict.fromkeys(names))


def all_but(*keep: str) -> tuple[str, ...]:
    """The hold-out list that leaves only `keep` ('axis=value') on their axes (other axes untouched)."""
    kept = parse_looks(list(keep))
    axes = {name.partition("=")[0] for name in kept}
    return tuple(f"{axis}={value}" for axis in AXES if axis in axes for value in LOOKS[axis] if f"{axis}={value}" not in kept)


# the renderer's look before the looks (the previous default model's training pictures)
STANDARD = all_but("leaf_colour=species", "leaf_shape=species", "substrate=peat", "tray_material=white_foam",
                   "tray_material=black_plastic")


def draw_looks(rng: np.random.Generator, hold_out: Iterable[str] = (), show: str | None = None) -> dict[str, str]:
    """One value per axis: `show` ('axis=value') fixed, the other axes drawn from the values not held out."""
    held = set(parse_looks(list(hold_out)))
    fixed_axis, _, fixed_value = (show or "").partition("=")
    chosen = {}
    for axis, values in LOOKS.items():
        if axis == fixed_axis:
            chosen[axis] = fixed_value
            continue
        allowed = [v for v in values if f"{axis}={v}" not in held]
        if not allowed:
            raise SceneError(f"every {axis} look is held out: leave at least one for training")
        chosen[axis] = str(allowed[int(rng.integers(len(allowed)))])
    return chosen


def look_overrides(chosen: Mapping[str, str], rng: np.random.Generator) -> tuple[dict, dict]:
    """(random_truth changes, SceneParams changes) of the chosen looks."""
    truth: dict = {}
    params: dict = {}
    for axis, value in chosen.items():
        look = LOOKS[axis][value]
        truth.update(look.truth)
        params.update(look.draw_params(rng))
    return truth, params


def look_label(chosen: Mapping[str, str]) -> str:
    """The manifest's `looks` field: 'axis=value;axis=value' in axis order."""
    return ";".join(f"{axis}={chosen[axis]}" for axis in AXES)


def photo_extras(rng: np.random.Generator) -> dict:
    """Camera and light beyond `random_params`: cast shadows, glare, in-camera sharpening, strong colour casts.

    Each comes in a share of the pictures only, so the plain ones stay the majority."""
    extras: dict = {}
    if rng.uniform() < 0.25:
        extras.update(shadow=float(rng.uniform(0.15, 0.55)), shadow_edge=float(rng.uniform(-0.35, 0.35)))
    if rng.uniform() < 0.2:
        extras["glare"] = float(rng.uniform(0.05, 0.35))
    if rng.uniform() < 0.3:
        extras["sharpen"] = float(rng.uniform(0.3, 1.5))
    if rng.uniform() < 0.25:  # a strong cast: sodium lamp (warm), daylight shade (cool), LED grow light (magenta)
        warm, tint = float(rng.normal(0.0, 0.2)), float(rng.normal(0.0, 0.08))
        extras["white_balance"] = (1.0 + warm, 1.0 + tint, 1.0 - warm)
    if rng.uniform() < 0.3:
        extras["jpeg_quality"] = int(rng.integers(35, 70))
    return extras
