"""What grows in each cell: the per-cell ground truth the renderer draws and the classifier is scored on.

Classes are defined by the seedling's own leaf area as a share of the cell's box (pitch_x x pitch_y),
so they hold at any tray size and resolution: weak plants stay below WEAK_MAX_AREA_FRACTION, healthy
ones above HEALTHY_MIN_AREA_FRACTION, with a factor-of-two gap a leaf-area threshold can sit in
(the real photographs: weak below 1.1%, clear healthy above 4.5%). The renderer scales each plant to
its `size_frac`, so the drawn area is the truth's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from core.config import CLASSES  # the one class list (re-exported by scene)
from core.tray import TraySpec
from core.typedconfig import ConfigError, build, opt
from scene.params import SceneError, _is_number
from scene.species import LEAF_COLOURS, LEAF_SHAPES, SPECIES

WEAK_AREA_FRACTION = (0.003, 0.02)
HEALTHY_AREA_FRACTION = (0.04, 0.30)
WEAK_MAX_AREA_FRACTION = WEAK_AREA_FRACTION[1]
# a late germinator's age: from cotyledons just open to its first true leaves
LATE_WEAK_DAYS = (5.0, 15.0)
SPROUTS_PER_MM2 = (0.02, 0.15)  # density of leaf-green specks in an algal growth (log-uniform)
HEALTHY_MIN_AREA_FRACTION = HEALTHY_AREA_FRACTION[0]


@dataclass(frozen=True)
class CellTruth:
    """One cell. Angles in degrees in the tray plane (0 = +x, towards higher columns; 90 = +y, higher rows).

    fallen: a failed replant, the plug lying on its side with the leaves sideways (class "weak": the
    cell is unqualified and is culled again). plug False: the cavity is empty of substrate (a culled
    cell). plant_seed None: derived from the render seed and the cell index.
    """

    cls: str = "healthy"
    stage_days: float = 18.0
    size_frac: float = 0.12  # own leaf area / cell box area (pitch_x_mm * pitch_y_mm)
    species: str = "pepper"
    offset_mm: tuple[float, float] = (0.0, 0.0)  # stem base from the cell centre
    rotation_deg: float = 0.0
    tilt_deg: float = 0.0  # lean of the stem from vertical
    tilt_dir_deg: float = 0.0
    pale: float = 0.0  # 0 green .. 1 pale yellow (chlorotic)
    hue_shift: float = 0.0  # OpenCV hue units added to the species' colour
    single_cotyledon: bool = False
    true_leaves: int | None = None  # None: from the species and stage
    cross_dir_deg: float | None = None  # a leaf reaching into the neighbour that way
    moss: float = 0.0  # share of the substrate covered by moss or algae (0..1)
    sprouts: float = 0.0  # algal growth in the moss patches: dark film with leaf-green specks, per mm^2 (0: plain moss)
    fallen: bool = False
    plug: bool = True
    label: bool = False  # a white plant label stuck in the cell (a distractor: not a leaf)
    leaf_colour: str = "species"  # a band of scene.species.LEAF_COLOURS ("species": the species' own)
    leaf_shape: str | None = None  # a scene.species.LEAF_SHAPES name for the true leaves (None: the species')
    plant_seed: int | None = None

    def __post_init__(self) -> None:
        if self.cls not in CLASSES:
            raise SceneError(f"cell class {self.cls!r} is not one of {', '.join(CLASSES)}")
        if self.species not in SPECIES:
            raise SceneError(f"species {self.species!r} is not one of {', '.join(SPECIES)}")
        for name, low, high in (
            ("stage_days", 0.0, 120.0),
            ("size_frac", 0.0, 1.0),
            ("tilt_deg", 0.0, 80.0),
            ("pale", 0.0, 1.0),
            ("moss", 0.0, 1.0),
            ("sprouts", 0.0, 5.0),
            ("hue_shift", -30.0, 30.0),
            ("rotation_deg", -720.0, 720.0),
            ("tilt_dir_deg", -720.0, 720.0),
        ):
            value = getattr(self, name)
            if not _is_number(value) or not low <= value <= high:
                raise SceneError(f"cell truth {name} must be a number in {low:g}..{high:g}, got {value!r}")
        if len(self.offset_mm) != 2 or not all(_is_number(v) for v in self.offset_mm):
            raise SceneError(f"cell truth offset_mm must be two numbers, got {self.offset_mm!r}")
        if self.cross_dir_deg is not None and not _is_number(self.cross_dir_deg):
            raise SceneError(f"cell truth cross_dir_deg must be a number or None, got {self.cross_dir_deg!r}")
        if self.true_leaves is not None and (not isinstance(self.true_leaves, int) or not 0 <= self.true_leaves <= 16):
            raise SceneError(f"cell truth true_leaves must be an integer 0..16 or None, got {self.true_leaves!r}")
        if self.leaf_colour not in LEAF_COLOURS:
            raise SceneError(f"leaf colour {self.leaf_colour!r} is not one of {', '.join(LEAF_COLOURS)}")
        if self.leaf_shape is not None and self.leaf_shape not in LEAF_SHAPES:
            raise SceneError(f"leaf shape {self.leaf_shape!r} is not one of {', '.join(LEAF_SHAPES)}")
        if self.has_plant and self.size_frac <= 0:
            raise SceneError(f"a {self.cls} cell needs size_frac > 0")
        if self.has_plant and not self.plug and not self.fallen:
            raise SceneError("a seedling needs its plug (plug=False is a culled, empty cavity)")

    @property
    def has_plant(self) -> bool:
        return self.cls != "empty"

    def replace(self, **changes) -> CellTruth:
        return dataclasses.replace(self, **changes)

    @classmethod
    def empty(
        cls, *, moss: float = 0.0, plug: bool = True, species: str = "pepper", label: bool = False, sprouts: float = 0.0
    ) -> CellTruth:
        return cls(cls="empty", stage_days=0.0, size_frac=0.0, moss=moss, plug=plug, species=species, label=label, sprouts=sprouts)


def true_leaf_count(truth: CellTruth) -> int:
    """True leaves a seedling of this species shows at its age (cotyledons only before the first)."""
    if truth.true_leaves is not None:
        return truth.true_leaves
    species = SPECIES[truth.species]
    if truth.stage_days < species.first_leaf_day:
        return 0
    return min(species.max_true_leaves, 1 + int((truth.stage_days - species.first_leaf_day) / species.days_per_leaf))


def healthy_size_frac(stage_days: float) -> float:
    """Typical own leaf area share of a healthy seedling at an age: a cotyledon pair at 8-10 days, then growing."""
    return min(0.24, 0.05 + max(0.0, stage_days - 8.0) * 0.008)


def _fraction(doc: str, default: float):
    return opt(default, min=0.0, max=1.0, doc=doc)


def _check_weak_size(value: tuple[float, float]) -> str | None:
    low, high = value
    if not 0 < low <= high <= HEALTHY_AREA_FRACTION[0]:
        return f"must be 0 < low <= high <= {HEALTHY_AREA_FRACTION[0]}"
    return None


def _check_days(value: tuple[float, float]) -> str | None:
    low, high = value
    return None if 0 < low <= high <= 120 else "must be 0 < low <= high <= 120 days"


@dataclass(frozen=True)
class TruthOptions:
    """How `random_truth` fills a tray: a typed options section (core.typedconfig), checked as a whole.

    The unqualified count is the fraction of the cells rounded at random (so 15% of 50 is 7 or 8),
    placed at random; of those, `weak_share` hold a weak seedling (small, pale, often a single
    cotyledon, or a fallen plug at `fallen_rate`) and the rest are empty. The defaults draw the
    standard trays (and, for the same seed, the same trays as before the options had a type).
    """

    unqualified_fraction: float = _fraction("share of the cells that are empty or weak", 0.15)
    stage_days: tuple[float, float] = opt((8.0, 30.0), min=0.0, max=120.0, unit="days", check=_check_days,
                                          doc="the tray's age is drawn from this range (low = high: that age)")
    crossing_rate: float = _fraction("share of the healthy seedlings with true leaves that reach into a neighbour", 0.05)
    weak_share: float = _fraction("share of the unqualified cells holding a weak seedling (the rest are empty)", 0.55)
    moss_rate: float = _fraction("share of the cells with moss or algae on the substrate", 0.10)
    fallen_rate: float = _fraction("share of the weak seedlings that are a fallen plug", 0.0)
    offcentre_rate: float = _fraction("share of the seedlings away from the cell centre", 0.15)
    tilt_rate: float = _fraction("share of the seedlings leaning", 0.15)
    label_rate: float = _fraction("share of the cells with a white plant label (a distractor)", 0.01)
    species: str = opt("", choices=("", *sorted(SPECIES)), doc="the crop ('' : drawn at random)")
    weak_size_frac: tuple[float, float] = opt(WEAK_AREA_FRACTION, min=0.0, max=1.0, check=_check_weak_size,
                                              doc="weak seedlings' own leaf area share of the cell, drawn log-uniformly")
    late_weak_share: float = _fraction("share of the weak seedlings that germinated late: tiny compact rosettes "
                                       "(LATE_WEAK_DAYS old), not shrunken copies of their neighbours", 0.0)
    weak_offcentre_reach: float = opt(0.2, min=0.08, max=0.4, unit="pitch",
                                      doc="how far off-centre weak seedlings lie (0.3: by the wall; healthy ones 0.2)")
    sprout_rate: float = _fraction("share of the mossy cells with an algal growth (dark film, leaf-green specks)", 0.0)
    leaf_colour: str = opt("species", choices=tuple(LEAF_COLOURS), doc="the tray's leaf colour band (scene.species)")
    leaf_shape: str = opt("species", choices=("species", *LEAF_SHAPES), doc="true leaves' shape ('species': its own)")


def truth_options(base: TruthOptions | None = None, **changes) -> TruthOptions:
    """TruthOptions from keyword changes (a single age for stage_days, None for a random species), checked."""
    if "stage_days" in changes and _is_number(changes["stage_days"]):
        changes["stage_days"] = (changes["stage_days"], changes["stage_days"])
    if "species" in changes and changes["species"] is None:
        changes["species"] = ""
    try:
        return build(TruthOptions, changes, base=base)
    except ConfigError as exc:
        raise SceneError(str(exc)) from None


def random_truth(spec: TraySpec, rng: np.random.Generator, options: TruthOptions | None = None, **changes) -> list[CellTruth]:
    """A tray as a nursery sows it (one crop and age), one CellTruth per cell, row-major; see TruthOptions."""
    o = truth_options(options, **changes) if changes or options is None else options
    species = o.species or str(rng.choice(sorted(SPECIES)))
    low, high = o.stage_days
    tray_days = float(rng.uniform(low, high)) if low < high else float(low)
    weak_low, weak_high = o.weak_size_frac
    unqualified_fraction, crossing_rate, weak_share = o.unqualified_fraction, o.crossing_rate, o.weak_share
    moss_rate, fallen_rate, offcentre_rate, tilt_rate = o.moss_rate, o.fallen_rate, o.offcentre_rate, o.tilt_rate
    label_rate, late_weak_share, sprout_rate = o.label_rate, o.late_weak_share, o.sprout_rate
    weak_offcentre_reach = o.weak_offcentre_reach
    look = {"leaf_colour": o.leaf_colour, "leaf_shape": None if o.leaf_shape == "species" else o.leaf_shape}

    count = spec.cell_count
    expected = unqualified_fraction * count
    n_unqualified = min(count, int(math.floor(expected + rng.uniform())))
    unqualified = set(rng.choice(count, size=n_unqualified, replace=False).tolist()) if n_unqualified else set()
    pitch = min(spec.pitch_x_mm, spec.pitch_y_mm)
    tray_hue = float(rng.uniform(-3.0, 3.0))
    first_leaf = SPECIES[species].first_leaf_day

    cells: list[CellTruth] = []
    for index in range(count):
        row, col = divmod(index, spec.cols)
        days = max(1.0, tray_days + float(rng.normal(0.0, 0.8)))
        common = dict(
            species=species,
            **look,
            rotation_deg=float(rng.uniform(0.0, 360.0)),
            hue_shift=float(np.clip(tray_hue + rng.normal(0.0, 2.0), -30, 30)),
            moss=float(rng.uniform(0.1, 0.6)) if rng.uniform() < moss_rate else 0.0,
            plant_seed=int(rng.integers(0, 2**31 - 1)),
            offset_mm=_offset(rng, pitch, offcentre_rate, weak_offcentre_reach if index in unqualified else 0.2),
            label=bool(rng.uniform() < label_rate),
        )
        if common["moss"] and sprout_rate > 0 and rng.uniform() < sprout_rate:
            common["sprouts"] = float(np.exp(rng.uniform(np.log(SPROUTS_PER_MM2[0]), np.log(SPROUTS_PER_MM2[1]))))
        if rng.uniform() < tilt_rate:
            common.update(tilt_deg=float(rng.uniform(8.0, 35.0)), tilt_dir_deg=float(rng.uniform(0.0, 360.0)))
        if index in unqualified:
            if rng.uniform() >= weak_share:
                cells.append(CellTruth.empty(moss=common["moss"], species=species, label=common["label"],
                                             sprouts=common.get("sprouts", 0.0)).replace(**look))
                continue
            fallen = rng.uniform() < fallen_rate
            stage = days - float(rng.uniform(0.0, 8.0))
            if late_weak_share > 0 and rng.uniform() < late_weak_share:
                stage = min(days, float(rng.uniform(*LATE_WEAK_DAYS)))
            cells.append(
                CellTruth(
                    cls="weak",
                    stage_days=max(1.0, stage),
                    size_frac=float(np.exp(rng.uniform(np.log(weak_low), np.log(weak_high)))),
                    pale=float(rng.uniform(0.3, 1.0)) if rng.uniform() < 0.6 else float(rng.uniform(0.0, 0.3)),
                    single_cotyledon=bool(rng.uniform() < 0.3),
                    fallen=fallen,
                    **common,
                )
            )
            continue
        size = healthy_size_frac(days) * float(np.exp(rng.normal(0.0, 0.18)))
        cross = None
        if days >= first_leaf and rng.uniform() < crossing_rate:
            cross = _crossing_direction(rng, spec, row, col)
            if cross is not None:
                size = max(size, 0.12)
        cells.append(
            CellTruth(
                cls="healthy",
                stage_days=days,
                size_frac=float(np.clip(size, HEALTHY_AREA_FRACTION[0] * 1.05, HEALTHY_AREA_FRACTION[1])),
                pale=float(rng.uniform(0.0, 0.25)),
                cross_dir_deg=cross,
                **common,
            )
        )
    return cells


def _offset(rng: np.random.Generator, pitch_mm: float, offcentre_rate: float, reach: float = 0.2) -> tuple[float, float]:
    """Stem base from the cell centre: mostly near it, `offcentre_rate` of the seedlings 0.08..reach pitch out."""
    if rng.uniform() < offcentre_rate:
        radius = rng.uniform(0.08, reach) * pitch_mm
    else:
        radius = abs(rng.normal(0.0, 0.03)) * pitch_mm
    angle = rng.uniform(0.0, 2 * math.pi)
    return (float(radius * math.cos(angle)), float(radius * math.sin(angle)))


def _crossing_direction(rng: np.random.Generator, spec: TraySpec, row: int, col: int) -> float | None:
    """Towards a neighbour that exists (leaves reaching over the tray's rim cross into nothing)."""
    options = [
        angle for angle, ok in ((0.0, col < spec.cols - 1), (90.0, row < spec.rows - 1), (180.0, col > 0), (270.0, row > 0)) if ok
    ]
    if not options:
        return None
    return float(rng.choice(options) + rng.uniform(-25.0, 25.0))
