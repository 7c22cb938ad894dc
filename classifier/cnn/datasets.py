"""Building cell-image data sets: from rendered bench scenes (exact truth) or from tray photographs.

Both go through `classifier.pipeline.analyse_tray`, so a training cell is cut exactly as the host
cuts a cell at run time. Photographs are labelled the IEEE Access paper's way, by the leaf-area
standard (no leaf -> empty, small -> weak, larger -> healthy: the threshold method of the
pipeline), and every auto-label is stored with the leaf area that gave it in `manifest.csv`, so a
person can review and move files between class folders before training. Whole trays go to one
split (train / val / test), chosen by a seeded shuffle of the trays.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from classifier.cnn.data import IMAGE_SUFFIXES, SPLITS, TRAY_SEPARATOR, DatasetError
from classifier.errors import RoiError
from classifier.photo_spec import spec_for_box
from classifier.roi import parse_roi
from core.config import CLASSES, ClassifierConfig, TrayConfig
from core.errors import UserError
from core.tray import PRESETS, TraySpec

MANIFEST_FIELDS = (
    "split", "class", "path", "tray_id", "row", "col", "label_source", "leaf_area_px", "leaf_area_mm2",
    "leaf_fraction", "threshold_class", "cell_px", "tray", "material", "seed", "stage_days", "crossing_in", "source",
    "looks",
)
MAX_TRAY_PX = 4000  # longest rendered tray side: keeps one render under a few seconds on 2 cores


def assign_splits(n_trays: int, val_fraction: float, test_fraction: float, seed: int) -> list[str]:
    """The split of each tray: a seeded shuffle, test first, then validation, the rest training."""
    if not (0 <= val_fraction <= 1 and 0 <= test_fraction <= 1 and val_fraction + test_fraction <= 1):
        raise DatasetError(f"split fractions val {val_fraction:g} + test {test_fraction:g} must lie in 0..1")
    n_test = round(n_trays * test_fraction)
    n_val = min(n_trays - n_test, round(n_trays * val_fraction))
    order = np.random.default_rng(seed).permutation(n_trays)
    splits = ["train"] * n_trays
    for rank, tray in enumerate(order):
        if rank < n_test:
            splits[tray] = "test"
        elif rank < n_test + n_val:
            splits[tray] = "val"
    return splits


class DatasetWriter:
    """Writes OUT/<split>/<class>/<tray>__rRRcCC.png plus OUT/manifest.csv; cells larger than max_px are shrunk."""

    def __init__(self, out: str | Path, max_px: int):
        self.out = Path(out)
        if self.out.exists() and any(self.out.iterdir()):
            raise DatasetError(f"data set {self.out}: folder exists and is not empty; choose a new one")
        self.max_px = max_px
        self.rows: list[dict] = []
        self.out.mkdir(parents=True, exist_ok=True)

    def add(self, split: str, cls: str, tray_id: str, row: int, col: int, image: np.ndarray, **info) -> None:
        if TRAY_SEPARATOR in tray_id:
            raise DatasetError(f"tray id {tray_id!r} must not contain {TRAY_SEPARATOR!r}")
        h, w = image.shape[:2]
        if max(h, w) > self.max_px:
            scale = self.max_px / max(h, w)
            image = cv2.resize(image, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
        relative = Path(split) / cls / f"{tray_id}{TRAY_SEPARATOR}r{row:02d}c{col:02d}.png"
        (self.out / relative).parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(self.out / relative), image):
            raise DatasetError(f"could not write {self.out / relative}")
        self.rows.append({"split": split, "class": cls, "path": relative.as_posix(), "tray_id": tray_id, "row": row,
                          "col": col, "cell_px": max(h, w), **info})

    def finish(self, description: dict) -> dict:
        with (self.out / "manifest.csv").open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=MANIFEST_FIELDS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(self.rows)
        counts = {s: dict(Counter(r["class"] for r in self.rows if r["split"] == s)) for s in SPLITS}
        trays = {s: len({r["tray_id"] for r in self.rows if r["split"] == s}) for s in SPLITS}
        summary = {**description, "images": len(self.rows), "trays_per_split": trays, "images_per_split_and_class": counts}
        (self.out / "dataset.json").write_text(json.dumps(summary, indent=1) + "\n")
        return summary


# --- (a) rendered scenes ------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneRecipe:
    """What varies from one rendered tray to the next; the defaults cover what the default model must handle."""

    presets: tuple[int, ...] = tuple(sorted(PRESETS))
    cell_px: tuple[float, float] = (48.0, 420.0)  # cell pitch in the photograph, drawn log-uniformly
    stage_days: tuple[float, float] = (7.0, 35.0)  # emergence (a cotyledon pair) .. 4-5 true leaves
    unqualified_fraction: tuple[float, float] = (0.3, 0.6)  # more bad cells than a nursery has: class balance
    crossing_rate: tuple[float, float] = (0.05, 0.45)  # plants overflowing their cell into a neighbour
    label_rate: tuple[float, float] = (0.0, 0.08)  # white plant labels stuck in cells: distractors
    weak_size_frac: tuple[float, float] = (0.0015, 0.02)  # down to the tiniest weak seedlings of the real photos
    # ... but never below this own leaf area in the photograph (px^2): the Agronomy 2022 pipeline's 5 x 5 px
    # opening, under which a seedling is a speck to any camera-based method (in 60-80 px cells, blurred, a
    # 0.15 % seedling is a 2 x 2 px smudge, indistinguishable from grit: a label no picture supports)
    weak_min_px2: float = 25.0
    # moss and algae in this share of the cells (under weak seedlings too), of which sprout_rate are algal
    # growths: a dark film with leaf-green specks, the speckle the tiniest seedlings must be told apart from
    moss_rate: tuple[float, float] = (0.05, 0.6)
    sprout_rate: tuple[float, float] = (0.3, 0.9)
    late_weak_share: tuple[float, float] = (0.2, 0.7)  # weak seedlings that germinated late: tiny compact rosettes
    offcentre_rate: tuple[float, float] = (0.15, 0.4)  # seedlings away from the cell centre ...
    weak_offcentre_reach: tuple[float, float] = (0.3, 0.3)  # ... weak ones as far as the wall (pitch)
    # looks (scene.looks, 'axis=value'): values never drawn, and, when given, the looks the trays show in turn
    # (one per tray, the other axes drawn from what is not held out): the held-out robustness test set
    hold_out: tuple[str, ...] = ()
    show: tuple[str, ...] = ()
    photo_extras: bool = True  # cast shadows, glare, sharpening, strong casts, hard JPEG (scene.looks.photo_extras)

    def __post_init__(self) -> None:
        from scene.looks import parse_looks

        object.__setattr__(self, "hold_out", parse_looks(self.hold_out))
        object.__setattr__(self, "show", parse_looks(self.show))

    def tray(self, index: int, seed: int) -> dict:
        """The i-th tray: presets in turn, shown looks in turn, the rest drawn from the seed."""
        from scene.looks import draw_looks, look_overrides

        rng = np.random.default_rng([seed, index])
        preset = self.presets[index % len(self.presets)]
        # shown looks step on once per round of presets too, so each look meets every preset
        show = self.show[(index + index // len(self.presets)) % len(self.show)] if self.show else None
        looks = draw_looks(rng, self.hold_out, show)
        truth_looks, param_looks = look_overrides(looks, rng)
        material = str(param_looks["material"])
        spec = TrayConfig().tray_spec(str(preset))
        pitch_mm = max(spec.pitch_x_mm, spec.pitch_y_mm)
        low, high = self.cell_px
        high = min(high, MAX_TRAY_PX * pitch_mm / spec.outer_x_mm)
        low = min(low, high)
        cell_px = float(math.exp(rng.uniform(math.log(low), math.log(high))))
        stage = float(rng.uniform(*self.stage_days))
        box_px2 = spec.pitch_x_mm * spec.pitch_y_mm * (cell_px / pitch_mm) ** 2
        weak_low, weak_high = self.weak_size_frac
        return {
            "weak_size_frac": (min(weak_high, max(weak_low, self.weak_min_px2 / box_px2)), weak_high),
            "spec": spec,
            "material": material,
            "tray_px": cell_px * spec.outer_x_mm / pitch_mm,
            "stage_days": (max(1.0, stage - 3.0), stage + 3.0),
            "unqualified_fraction": float(rng.uniform(*self.unqualified_fraction)),
            "crossing_rate": float(rng.uniform(*self.crossing_rate)),
            "label_rate": float(rng.uniform(*self.label_rate)),
            "moss_rate": float(rng.uniform(*self.moss_rate)),
            "sprout_rate": float(rng.uniform(*self.sprout_rate)),
            "late_weak_share": float(rng.uniform(*self.late_weak_share)),
            "offcentre_rate": float(rng.uniform(*self.offcentre_rate)),
            "weak_offcentre_reach": float(rng.uniform(*self.weak_offcentre_reach)),
            "looks": looks,
            "truth_looks": truth_looks,
            "param_looks": param_looks,
            "rng": rng,
        }


def draw_scene(recipe: SceneRecipe, index: int, seed: int) -> tuple[dict, list, object, int]:
    """The i-th tray's plan, cell truths, scene parameters and render seed, as every rendered set draws them."""
    from scene import random_params, random_truth
    from scene.looks import photo_extras

    plan = recipe.tray(index, seed)
    spec, rng = plan["spec"], plan["rng"]
    drawn = ("unqualified_fraction", "stage_days", "crossing_rate", "label_rate", "moss_rate", "sprout_rate", "late_weak_share",
             "offcentre_rate", "weak_offcentre_reach")
    truth = random_truth(spec, rng, weak_size_frac=plan["weak_size_frac"], **{key: plan[key] for key in drawn},
                         **plan["truth_looks"])
    extras = photo_extras(rng) if recipe.photo_extras else {}
    params = random_params(rng, **{**extras, **plan["param_looks"]}, tray_px=plan["tray_px"])
    return plan, truth, params, int(rng.integers(2**31))


def render_scene_cells(index: int, seed: int, recipe: SceneRecipe, config: ClassifierConfig) -> Iterator[tuple[object, dict]]:
    """(CellAnalysis, info) for every cell of the i-th rendered tray, labelled by the scene's truth."""
    from classifier.pipeline import analyse_tray
    from scene import render_tray
    from scene.looks import look_label

    plan, truth, params, render_seed = draw_scene(recipe, index, seed)
    spec = plan["spec"]
    scene = render_tray(spec, truth, params, seed=render_seed)
    # the tray's true outline: a data set must not inherit a region finder's rare miss as wrong labels; and no
    # wall-contrast floor (that guards against regions without a tray: here the tray is there, if low-contrast,
    # e.g. grey plastic on a dark belt, and the grid fit's shift is bounded by grid_refine_pitch)
    cut = dataclasses.replace(config, min_grid_contrast=0.0)
    analysis = analyse_tray(scene.image, spec, roi=np.asarray(scene.tray_corners_px), method="threshold", config=cut)
    for cell, cell_truth in zip(analysis.cells, scene.truth, strict=True):
        yield cell, {
            "label": cell_truth.cls, "label_source": "scene truth", "tray": spec.name or f"{spec.rows}x{spec.cols}",
            "material": plan["material"], "seed": f"{seed}:{index}:{render_seed}", "stage_days": round(cell_truth.stage_days, 1),
            # a neighbour's leaf reaches into this cell: the threshold method's failure mode
            "crossing_in": int(bool(scene.neighbour_crossing[cell.index])),
            "looks": look_label(plan["looks"]),
        }


def build_scene_dataset(
    out: str | Path,
    *,
    trays: int,
    seed: int,
    val_fraction: float = 0.1,
    test_fraction: float = 0.1,
    max_px: int = 128,
    recipe: SceneRecipe = SceneRecipe(),
    config: ClassifierConfig | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
) -> dict:
    if trays < 1:
        raise DatasetError("--trays must be at least 1")
    config = config or ClassifierConfig()
    splits = assign_splits(trays, val_fraction, test_fraction, seed)
    writer = DatasetWriter(out, max_px)
    for index in progress(range(trays)):
        tray_id = f"scene{seed}-{index:05d}"
        for cell, info in render_scene_cells(index, seed, recipe, config):
            writer.add(splits[index], info.pop("label"), tray_id, cell.row, cell.col, cell.image, source="render_tray",
                       **_leaf_info(cell), **info)
    return writer.finish({"kind": "rendered scenes", "trays": trays, "seed": seed, "val_fraction": val_fraction,
                          "test_fraction": test_fraction, "max_px": max_px, "recipe": _recipe_dict(recipe)})


def _recipe_dict(recipe: SceneRecipe) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in recipe.__dict__.items()}


def _leaf_info(cell) -> dict:
    f = cell.features
    return {"leaf_area_px": int(f["leaf_area_px"]), "leaf_area_mm2": round(float(f["leaf_area_mm2"]), 2),
            "leaf_fraction": round(float(f.get("leaf_fraction", 0.0)), 5), "threshold_class": cell.cls}


# --- (b) photographs ----------------------------------------------------------------------------


@dataclass(frozen=True)
class PhotoTray:
    """One tray in a photograph: its region and grid (and, from a labels file, the cells' true classes)."""

    image_path: Path
    spec: TraySpec
    roi: object  # anything classifier.roi.parse_roi takes
    truth: dict[tuple[int, int], dict] | None = None


def trays_from_labels(labels_path: str | Path) -> list[PhotoTray]:
    """The trays of a labels.json (`shared/data/real` format: image, trays[roi x0,y0,x1,y1, rows, cols, cells]); a
    tray's roi may also be its four corners (8 numbers, TL TR BR BL) or left out (the pipeline finds the tray)."""
    labels_path = Path(labels_path)
    try:
        data = json.loads(labels_path.read_text())
        image = labels_path.parent / data["image"]
        trays = []
        for number, tray in enumerate(data["trays"], start=1):
            rows, cols = int(tray["rows"]), int(tray["cols"])
            if rows < 1 or cols < 1:
                raise ValueError(f"tray {number}: rows and cols must be at least 1, got {rows} x {cols}")
            roi = tuple(float(v) for v in tray["roi"]) if tray.get("roi") is not None else None
            if roi is not None:
                parse_roi(roi)  # a region the pipeline would refuse (not 4 or 8 numbers, a bad box) is this file's fault
            truth = _labelled_cells(number, rows, cols, tray.get("cells", [])) or None
            trays.append(PhotoTray(image, spec_for_box(rows, cols, roi), "auto" if roi is None else roi, truth))
    except (OSError, ValueError, KeyError, TypeError, RoiError) as exc:
        raise DatasetError(f"labels {labels_path}: not a usable labels file ({type(exc).__name__}: {exc})") from None
    return trays


def _labelled_cells(number: int, rows: int, cols: int, cells: list) -> dict[tuple[int, int], dict]:
    """A tray's labelled cells by (row, col), each class as the classifier names it ("Healthy ", "WEAK" are a person's
    way of writing healthy and weak); a cell outside the grid, named twice or of another class is the file's fault."""
    out: dict[tuple[int, int], dict] = {}
    for cell in cells:
        row, col = int(cell["row"]), int(cell["col"])
        where = f"tray {number}: cell ({row},{col})"
        if not (1 <= row <= rows and 1 <= col <= cols):
            raise ValueError(f"{where} lies outside its {rows}x{cols} grid")
        if (row, col) in out:
            raise ValueError(f"{where} is labelled twice")
        cls = str(cell["class"]).strip().lower()
        if cls not in CLASSES:
            raise ValueError(f"{where} has class {cell['class']!r}; classes are {', '.join(CLASSES)}")
        if not isinstance(cell.get("borderline", False), bool):
            raise ValueError(f"{where}: borderline must be true or false, got {cell['borderline']!r}")
        out[(row, col)] = {**cell, "class": cls}
    return out


def photo_trays(folder: str | Path, spec: TraySpec | None, roi) -> list[PhotoTray]:
    """Every tray in a folder of photographs: labels.json files where present, else each image with --tray/--roi."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"photographs {folder}: not a folder")
    found: list[PhotoTray] = []
    labelled: set[Path] = set()
    for labels in sorted(folder.rglob("*.json")):
        for tray in trays_from_labels(labels):
            found.append(tray)
            labelled.add(tray.image_path.resolve())
    for image in sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES):
        if image.resolve() in labelled:
            continue
        if spec is None:
            raise DatasetError(f"{image}: no labels.json names its trays; give --tray SPEC (and --roi)")
        found.append(PhotoTray(image, spec, roi))
    if not found:
        raise DatasetError(f"photographs {folder}: no images ({', '.join(IMAGE_SUFFIXES)}) found")
    return found


def analyse_photo_tray(tray: PhotoTray, *, method: str, config: ClassifierConfig, cnn=None):
    from classifier.images import read_image  # names the file and what is wrong: missing, empty, truncated, not an image
    from classifier.pipeline import analyse_tray

    image = read_image(tray.image_path)
    return analyse_tray(image, tray.spec, roi=tray.roi, method=method, config=config, cnn=cnn, source=str(tray.image_path))


def build_photo_dataset(
    folder: str | Path,
    out: str | Path,
    *,
    spec: TraySpec | None,
    roi="auto",
    seed: int = 0,
    val_fraction: float = 0.15,
    test_fraction: float = 0.0,
    max_px: int = 128,
    config: ClassifierConfig | None = None,
    progress: Callable[[Iterable], Iterable] = lambda it: it,
) -> dict:
    """Cells of every tray in the folder. A tray whose labels file names its cells' classes is labelled by the
    person who wrote it (`label_source` person; its cells the file does not name are left out); any other tray
    by the leaf-area rule. A tray the vision cannot split into cells is skipped and listed in the summary."""
    config = config or ClassifierConfig()
    trays = photo_trays(folder, spec, roi)
    splits = assign_splits(len(trays), val_fraction, test_fraction, seed)
    writer = DatasetWriter(out, max_px)
    stems = Counter()
    skipped, left_out = [], 0
    for index in progress(range(len(trays))):
        tray = trays[index]
        stem = "".join(ch if ch.isalnum() or ch in "-." else "-" for ch in tray.image_path.stem)
        stems[stem] += 1
        tray_id = f"{stem}-t{stems[stem]}"
        try:
            analysis = analyse_photo_tray(tray, method="threshold", config=config)
        except UserError as exc:
            skipped.append(f"{tray.image_path.name} tray {stems[stem]}: {exc}")
            continue
        for cell in analysis.cells:
            label, source = cell.cls, "leaf-area rule"
            if tray.truth is not None:
                named = tray.truth.get((cell.row, cell.col))
                if named is None:
                    left_out += 1
                    continue
                label, source = named["class"], "person"  # checked when the labels were read (_labelled_cells)
            writer.add(splits[index], label, tray_id, cell.row, cell.col, cell.image, label_source=source,
                       tray=f"{tray.spec.rows}x{tray.spec.cols}", source=str(tray.image_path), **_leaf_info(cell))
    standard = {"weak_area_fraction": config.weak_area_fraction, "healthy_area_fraction": config.healthy_area_fraction,
                "weak_area_mm2": config.weak_area_mm2, "healthy_area_mm2": config.healthy_area_mm2}
    return writer.finish({"kind": "photographs: a person's labels where a labels file gives them, else the leaf-area "
                                  "rule (review manifest.csv)", "folder": str(folder),
                          "trays": len(trays), "seed": seed, "val_fraction": val_fraction, "test_fraction": test_fraction,
                          "max_px": max_px, "standard": standard, "skipped_trays": skipped,
                          "unlabelled_cells_left_out": left_out})


# --- (c) the operator's corrections in the host's records ---------------------------------------


def build_records_dataset(db_path: str | Path, out: str | Path, *, max_px: int = 128, config: ClassifierConfig | None = None,
                          progress: Callable[[Iterable], Iterable] = lambda it: it) -> dict:
    """Every corrected cell in the host's records, cut from the stored rectified picture of its tray as the host
    cut it (`label_source` person, the latest correction of each cell). All go to the training split: a
    fine-tune on corrections has no validation split of its own (host/corrections.py keeps the rows)."""
    import sqlite3

    config = config or ClassifierConfig()
    db_path = Path(db_path)
    if not db_path.is_file():
        raise DatasetError(f"records {db_path}: no such file")
    try:
        db = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
        db.row_factory = sqlite3.Row
        rows = [dict(r) for r in db.execute("SELECT * FROM corrections ORDER BY tray_id, idx, id")]
        db.close()
    except sqlite3.DatabaseError as exc:
        raise DatasetError(f"records {db_path}: no corrections table to read ({exc})") from None
    latest = {(r["tray_id"], r["idx"]): r for r in rows}  # a later correction of a cell replaces an earlier one
    if not latest:
        raise DatasetError(f"records {db_path}: no corrected cells yet (correct cells on the dashboard's Images page)")
    writer = DatasetWriter(out, max_px)
    pictures: dict[str, np.ndarray] = {}
    for row in progress(list(latest.values())):
        path = row["image_path"]
        if path not in pictures:
            image = cv2.imread(str(path), cv2.IMREAD_COLOR) if path else None
            if image is None:
                raise DatasetError(f"tray {row['tray_id']}: its stored picture {path} is missing or unreadable")
            pictures[path] = image
        crop = cell_crop(pictures[path], json.loads(row["box_px"]), config.cell_margin_pct)
        writer.add("train", row["new_cls"], f"records-t{row['tray_id']}", row["row"], row["col"], crop,
                   label_source="person", source=f"{db_path.name}: tray {row['tray_id']} by {row['user']}",
                   threshold_class=row["old_cls"] or "")
    return writer.finish({"kind": "the operator's corrections from the host's records", "records": str(db_path),
                          "trays": len({r["tray_id"] for r in latest.values()}), "max_px": max_px,
                          "corrections": len(rows)})


def cell_crop(rectified: np.ndarray, box_px, margin_pct: float) -> np.ndarray:
    """The crop the pipeline gives the classifier: the cell's box in the rectified tray with the configured margin."""
    from classifier.pipeline import _crop

    return _crop(rectified, tuple(int(v) for v in box_px), margin_pct)


__all__ = ["CLASSES", "DatasetWriter", "PhotoTray", "SceneRecipe", "assign_splits", "build_photo_dataset",
           "build_records_dataset", "build_scene_dataset", "cell_crop", "photo_trays", "trays_from_labels"]
