"""Bench scene renderer: API, determinism, truth statistics, every preset and material, errors, preview tool."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.tray import PRESETS, parse_tray_spec
from scene import (
    HEALTHY_AREA_FRACTION,
    LATE_WEAK_DAYS,
    SPROUTS_PER_MM2,
    WEAK_AREA_FRACTION,
    CellTruth,
    SceneError,
    SceneParams,
    random_params,
    random_truth,
    render_tray,
)

SMALL = SceneParams(tray_px=480.0)


def test_same_inputs_give_identical_bytes_and_other_seeds_differ():
    spec = parse_tray_spec("32")
    truth = random_truth(spec, np.random.default_rng(7))
    params = random_params(np.random.default_rng(1), tray_px=400.0)
    first = render_tray(spec, truth, params, seed=11)
    again = render_tray(spec, truth, params, seed=11)
    assert first.image.tobytes() == again.image.tobytes()
    assert first.jpeg == again.jpeg and len(first.jpeg) > 1000
    assert np.array_equal(first.own_leaf_area_px, again.own_leaf_area_px)
    other = render_tray(spec, truth, params, seed=12)
    assert other.image.tobytes() != first.image.tobytes()
    # another frame of the same scene differs only by sensor noise
    frame = render_tray(spec, truth, params.replace(frame=1), seed=11)
    diff = np.abs(frame.image.astype(int) - first.image.astype(int))
    assert 0 < diff.mean() < 3 * params.noise_sigma + 1


def test_random_truth_is_seeded_row_major_and_about_15_percent_unqualified():
    spec = parse_tray_spec("50")
    assert random_truth(spec, np.random.default_rng(3)) == random_truth(spec, np.random.default_rng(3))
    rng = np.random.default_rng(2024)
    trays = [random_truth(spec, rng) for _ in range(60)]
    assert all(len(tray) == spec.cell_count for tray in trays)
    unqualified = [sum(cell.cls != "healthy" for cell in tray) for tray in trays]
    assert set(unqualified) <= {7, 8}  # 15% of 50, rounded at random
    assert np.mean(unqualified) / 50 == pytest.approx(0.15, abs=0.01)
    cells = [cell for tray in trays for cell in tray]
    weak = [c for c in cells if c.cls == "weak"]
    empty = [c for c in cells if c.cls == "empty"]
    assert 0.4 < len(weak) / (len(weak) + len(empty)) < 0.7
    assert all(WEAK_AREA_FRACTION[0] <= c.size_frac <= WEAK_AREA_FRACTION[1] for c in weak)
    assert all(HEALTHY_AREA_FRACTION[0] <= c.size_frac <= HEALTHY_AREA_FRACTION[1] for c in cells if c.cls == "healthy")
    assert all(c.size_frac == 0 for c in empty)
    assert len({tray[0].species for tray in trays}) >= 4  # one crop per tray, many crops over trays
    assert all(len({c.species for c in tray}) == 1 for tray in trays)
    # a leaf crossing into a neighbour always points at a cell that exists
    for tray in trays:
        for index, cell in enumerate(tray):
            if cell.cross_dir_deg is not None:
                row, col = divmod(index, spec.cols)
                dx, dy = np.cos(np.radians(cell.cross_dir_deg)), np.sin(np.radians(cell.cross_dir_deg))
                target = (row + int(np.round(dy)), col + int(np.round(dx)))
                assert 0 <= target[0] < spec.rows and 0 <= target[1] < spec.cols
    stats = [random_truth(spec, np.random.default_rng(s), unqualified_fraction=0.5) for s in range(10)]
    assert np.mean([sum(c.cls != "healthy" for c in t) for t in stats]) == pytest.approx(25, abs=1)


@pytest.mark.parametrize("holes", sorted(PRESETS))
@pytest.mark.parametrize("material", ["white_foam", "black_plastic"])
def test_every_preset_and_material_renders_with_consistent_truth(holes, material):
    spec = parse_tray_spec(str(holes))
    truth = random_truth(spec, np.random.default_rng(holes))
    scene = render_tray(spec, truth, SMALL.replace(material=material), seed=holes)
    height, width = scene.image.shape[:2]
    assert scene.image.dtype == np.uint8 and scene.image.shape[2] == 3
    assert scene.cell_centres_px.shape == (holes, 2) and scene.tray_corners_px.shape == (4, 2)
    assert width == pytest.approx(480 * 1.08, abs=3)
    assert np.all(scene.cell_centres_px > 0) and np.all(scene.cell_centres_px < [width, height])
    has_plant = np.array([c.cls != "empty" for c in truth])
    assert np.all(scene.own_leaf_area_px[~has_plant] == 0)
    assert np.all(scene.own_leaf_area_px[has_plant] > 0)
    assert scene.mm_per_px == pytest.approx(540 / 480)
    record = json.loads(json.dumps(scene.to_dict()))
    assert [c["class"] for c in record["cells"]] == [c.cls for c in truth]


def test_drawn_leaf_area_is_the_truths_share_of_the_cell_box():
    spec = parse_tray_spec("50")
    truth = random_truth(spec, np.random.default_rng(5), crossing_rate=0.0)
    scene = render_tray(spec, truth, SceneParams.clean(tray_px=1000.0), seed=5)
    box_px = spec.pitch_x_mm * spec.pitch_y_mm * scene.px_per_mm**2
    for cell, area in zip(truth, scene.own_leaf_area_px, strict=True):
        if cell.cls != "empty":
            assert area / box_px == pytest.approx(cell.size_frac, rel=0.12, abs=3 / box_px)
    # without crossing leaves every plant keeps to its own box
    assert not scene.neighbour_crossing.any()
    assert np.array_equal(scene.green_in_box_px, scene.own_leaf_area_px)


def test_a_crossing_leaf_flags_the_neighbour_and_adds_green_to_its_box():
    spec = parse_tray_spec("21")
    truth = [CellTruth.empty() for _ in range(spec.cell_count)]
    truth[spec.index(2, 3)] = CellTruth(cls="healthy", stage_days=24, size_frac=0.15, cross_dir_deg=0.0, plant_seed=4)
    scene = render_tray(spec, truth, SceneParams.clean(tray_px=700.0), seed=1)
    right = spec.index(2, 4)
    assert scene.neighbour_crossing[right] and scene.neighbour_crossing.sum() == 1
    assert scene.green_in_box_px[right] > 0 and scene.own_leaf_area_px[right] == 0
    source = spec.index(2, 3)
    assert scene.green_in_box_px[source] + scene.green_in_box_px[right] == scene.own_leaf_area_px[source]


def test_changing_one_cell_leaves_the_rest_of_the_photograph_alone():
    """The bench world photographs a tray again after culling: only the culled cell may change."""
    spec = parse_tray_spec("32")
    truth = random_truth(spec, np.random.default_rng(9), crossing_rate=0.0)
    params = SceneParams(tray_px=500.0, blur_px=0.0, jpeg_quality=0)
    before = render_tray(spec, truth, params, seed=4)
    index = spec.index(2, 5)
    culled = list(truth)
    culled[index] = CellTruth.empty(plug=False)
    after = render_tray(spec, culled, params, seed=4)
    changed = np.any(before.image != after.image, axis=2)
    ys, xs = np.nonzero(changed)
    assert len(xs) > 100
    centre = before.cell_centres_px[index]
    pitch_px = spec.pitch_x_mm * before.px_per_mm
    assert np.abs(xs - centre[0]).max() < 0.75 * pitch_px and np.abs(ys - centre[1]).max() < 0.75 * pitch_px


def test_bad_input_is_refused_with_the_field_named():
    spec = parse_tray_spec("21")
    truth = random_truth(spec, np.random.default_rng(0))
    with pytest.raises(SceneError, match="21 cells but 20"):
        render_tray(spec, truth[:20])
    with pytest.raises(SceneError, match="material"):
        SceneParams(material="glass")
    with pytest.raises(SceneError, match="rotation_deg"):
        SceneParams(rotation_deg=float("nan"))
    with pytest.raises(SceneError, match="jpeg_quality"):
        SceneParams(jpeg_quality=101)
    with pytest.raises(SceneError, match="haze"):
        SceneParams(haze=0.9)
    with pytest.raises(SceneError, match="sprouts"):
        CellTruth.empty(moss=0.5, sprouts=-1.0)
    with pytest.raises(SceneError, match="cell class"):
        CellTruth(cls="dead")
    with pytest.raises(SceneError, match="size_frac"):
        CellTruth(cls="weak", size_frac=0.0)
    with pytest.raises(SceneError, match="unqualified_fraction"):
        random_truth(spec, np.random.default_rng(0), unqualified_fraction=1.5)
    with pytest.raises(SceneError, match="seed"):
        render_tray(spec, truth, seed=-1)


def test_preview_tool_writes_an_image_and_its_truth(tmp_path):
    from scene.__main__ import main

    out = tmp_path / "tray.png"
    assert main(["--tray", "21", "--seed", "3", "--out", str(out), "--tray-px", "300", "--overlay", "--json"]) == 0
    import cv2

    image = cv2.imread(str(out))
    assert image is not None and image.shape[1] > 300
    truth = json.loads(out.with_suffix(".json").read_text())
    assert len(truth["cells"]) == 21
    assert main(["--tray", "7", "--out", str(tmp_path / "x.png")]) == 2


def test_fallen_seedlings_and_culled_cavities_render_as_such():
    spec = parse_tray_spec("21")
    standing = CellTruth(cls="weak", stage_days=20, size_frac=0.12, plant_seed=5, tilt_dir_deg=30.0)
    truth = [CellTruth.empty() for _ in range(spec.cell_count)]
    truth[1], truth[3], truth[5] = standing, standing.replace(fallen=True), CellTruth.empty(plug=False)
    scene = render_tray(spec, truth, SceneParams.clean(tray_px=700.0), seed=1)
    # seen side-on, the fallen seedling's leaves show less area than the same plant standing
    assert 0 < scene.own_leaf_area_px[3] < 0.7 * scene.own_leaf_area_px[1]
    assert not scene.moss.any()
    grey = scene.image.mean(axis=2)

    def centre_mean(index):
        x, y = scene.cell_centres_px[index].round().astype(int)
        half = int(0.2 * spec.pitch_x_mm * scene.px_per_mm)
        return grey[y - half : y + half, x - half : x + half].mean()

    # the empty cavity is darker than a cell of substrate
    assert centre_mean(5) < 0.6 * centre_mean(4)


def test_random_params_stay_in_the_specified_envelope_and_keep_what_is_fixed():
    rng = np.random.default_rng(0)
    draws = [random_params(rng) for _ in range(200)]
    assert all(abs(p.rotation_deg) <= 8 and abs(p.tilt_x_deg) <= 8 and abs(p.tilt_y_deg) <= 8 for p in draws)
    assert all(p.cut_fraction <= 0.03 for p in draws) and any(p.cut_fraction > 0 for p in draws)
    assert {p.material for p in draws} == {"white_foam", "black_plastic"}
    assert not any(p.material == "white_foam" and p.background == "belt_white" for p in draws)
    assert not any(p.material == "black_plastic" and p.background == "belt_black" for p in draws)
    fixed = random_params(rng, material="white_foam", tray_px=777.0, jpeg_quality=0)
    assert (fixed.material, fixed.tray_px, fixed.jpeg_quality) == ("white_foam", 777.0, 0)


def test_truth_options_draw_late_germinators_seedlings_by_the_wall_and_algal_growths():
    spec = parse_tray_spec("72")
    pitch = min(spec.pitch_x_mm, spec.pitch_y_mm)
    options = dict(unqualified_fraction=0.5, stage_days=(28.0, 30.0), offcentre_rate=1.0, moss_rate=1.0)
    rng = np.random.default_rng(12)
    cells = [c for _ in range(4) for c in random_truth(spec, rng, late_weak_share=1.0, weak_offcentre_reach=0.3,
                                                        sprout_rate=1.0, **options)]
    weak = [c for c in cells if c.cls == "weak"]
    assert len(weak) > 20 and all(LATE_WEAK_DAYS[0] <= c.stage_days <= LATE_WEAK_DAYS[1] for c in weak)
    weak_reach = [np.hypot(*c.offset_mm) / pitch for c in weak]
    healthy_reach = [np.hypot(*c.offset_mm) / pitch for c in cells if c.cls == "healthy"]
    assert 0.25 < max(weak_reach) <= 0.3 + 1e-9 and max(healthy_reach) <= 0.2 + 1e-9
    assert all(SPROUTS_PER_MM2[0] <= c.sprouts <= SPROUTS_PER_MM2[1] for c in cells)
    # the defaults draw the standard trays: plain moss, weak seedlings up to 8 days behind the tray
    standard = random_truth(spec, np.random.default_rng(12), **options)
    assert all(c.sprouts == 0 for c in standard)
    assert all(c.stage_days > 16 for c in standard if c.cls == "weak")


def _substrate_px(params: SceneParams) -> np.ndarray:
    """BGR pixels of the middle half of every cell of an empty 21-cell tray, in the true top view."""
    spec = parse_tray_spec("21")
    scene = render_tray(spec, [CellTruth.empty() for _ in range(spec.cell_count)], params, seed=3)
    top = scene.rectified()
    pieces = []
    for index in range(spec.cell_count):
        x0, y0, x1, y1 = scene.cell_box_px(index)
        qx, qy = (x1 - x0) // 4, (y1 - y0) // 4
        pieces.append(top[y0 + qy : y1 - qy, x0 + qx : x1 - qx].reshape(-1, 3))
    return np.concatenate(pieces).astype(float)


def test_substrate_mix_and_haze_change_the_photograph_as_named():
    base = SceneParams.clean(tray_px=500.0)
    plain = _substrate_px(base)
    dark = _substrate_px(base.replace(peat_tone=0.5))
    assert np.median(dark.mean(axis=1)) < 0.65 * np.median(plain.mean(axis=1))
    grit = _substrate_px(base.replace(grit_cover=3.0))
    assert np.mean(grit.mean(axis=1) > 120) > 2 * np.mean(plain.mean(axis=1) > 120)
    pale = _substrate_px(base.replace(grit_cover=3.0, grit_pale=1.0))

    def orange(px):  # share of golden grains: red far above blue
        return np.mean(px[:, 2] - px[:, 0] > 70)

    assert orange(pale) < 0.3 * orange(grit)
    spec = parse_tray_spec("21")
    truth = random_truth(spec, np.random.default_rng(3))
    clear = render_tray(spec, truth, base, seed=3).image.astype(float)
    hazy = render_tray(spec, truth, base.replace(haze=0.4), seed=3).image.astype(float)
    # each channel pulled 40 % of the way to its mean: contrast down, colour kept
    assert hazy.std(axis=(0, 1)) == pytest.approx(0.6 * clear.std(axis=(0, 1)), rel=0.02)
    assert hazy.mean(axis=(0, 1)) == pytest.approx(clear.mean(axis=(0, 1)), abs=1.0)
