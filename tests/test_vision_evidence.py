"""The evidence rule (classifier/evidence.py), the tray review (classifier/review.py) and the nominal grid
of a region given by hand, on measured cells, synthetic trays and the real pot flat (shared/data/real,
PlantCV ROI tutorial, CC BY 4.0, Donald Danforth Plant Science Center)."""

import dataclasses
import json

import numpy as np
import pytest
from vision_rig import REAL, ROSETTE_STANDARD, needs_photos, real_spec, synthetic_tray

from classifier.errors import RoiError
from classifier.evidence import BARE, LARGE_PLANT_WORDS, PLANT, UNCLEAR, combine, read_evidence
from classifier.images import read_image
from classifier.pipeline import analyse_tray
from classifier.review import leaf_colour_trained, review_tray, tray_leaf_colour
from classifier.threshold import ThresholdStandard
from core.config import ClassifierConfig
from core.tray import parse_tray_spec
from core.typedconfig import build

STANDARD = ThresholdStandard(weak_mm2=1.0, healthy_mm2=30.0, softness=0.35)
SIDE_MM = 30.0
CELL_PX = 3600  # a 60 x 60 px cell at 2 px/mm: 900 mm^2
CNN_EMPTY = ("empty", 0.62, {"empty": 0.62, "weak": 0.2, "healthy": 0.18})
CNN_HEALTHY = ("healthy", 0.9, {"empty": 0.05, "weak": 0.05, "healthy": 0.9})


def measured(leaf_px=0, *, largest=None, components=1, offset_mm=0.0, border_share=0.0, moss=0.0, hue=45.0):
    """The features of one 60 x 60 px cell at 0.5 mm/px, as the pipeline reports them."""
    return {
        "leaf_area_px": leaf_px, "leaf_area_mm2": leaf_px * 0.25, "leaf_fraction": leaf_px / CELL_PX,
        "largest_component_px": leaf_px if largest is None else largest, "leaf_components": components if leaf_px else 0,
        "centroid_offset_mm": offset_mm, "border_green_fraction": 0.0, "border_leaf_share": border_share,
        "cell_area_px": CELL_PX, "moss_fraction": moss, "leaf_hue": hue if leaf_px else 0.0,
    }


class OneAnswerCnn:
    """A classifier that gives every cell the same answer (a CNN blind to what the tray shows)."""

    def __init__(self, cls: str, probabilities: dict[str, float]):
        self.answer = (cls, probabilities)

    def predict(self, cells):
        return [self.answer for _ in cells]


def judged(features, verdict=CNN_EMPTY, method="cnn"):
    evidence = read_evidence(features, STANDARD, SIDE_MM, 0.002)
    return evidence, combine(method, *verdict, evidence, 0.5)


def test_a_seedling_the_cnn_calls_empty_is_kept_by_its_leaf():
    # 540 px of a 3600 px cell (15 %): a pale 4-leaf seedling, in the cell's middle; combine's defaults are a tray of
    # leaves outside the trained colours (on trained ones the keep is unsure: the test below)
    evidence, verdict = judged(measured(540, largest=200, components=4, hue=33.0))
    assert evidence.kind == PLANT
    assert verdict.cls == "healthy" and verdict.confidence > 0.6 and not verdict.doubt
    assert "cnn said empty (p 0.62)" in verdict.overruled and "healthy by leaf area" in verdict.overruled
    # a cotyledon pair: weak, still not empty
    assert judged(measured(40))[1].cls == "weak"


@pytest.mark.parametrize("features, why", [
    (measured(300, largest=40, components=9), "scattered in 9 pieces"),
    (measured(300, offset_mm=14.0), "off the cell centre"),
    (measured(300, hue=12.0), "not leaf-coloured"),
    (measured(300, largest=120, components=3, moss=0.4), "moss or algae"),
])
def test_leaf_that_may_be_moss_or_specks_makes_an_empty_cell_weak_and_unsure(features, why):
    evidence, verdict = judged(features)
    assert evidence.kind == UNCLEAR and why in evidence.why
    # weak is culled and replanted as an empty cell is: never kept on such evidence, and unsure
    assert verdict.cls == "weak" and verdict.confidence == 0.5 and why in verdict.doubt and verdict.overruled


CNN_SURE_EMPTY = ("empty", 0.9, {"empty": 0.9, "weak": 0.06, "healthy": 0.04})


def sure_judged(features, sure_empty_p=0.85, verdict=CNN_SURE_EMPTY):
    return combine("cnn", *verdict, read_evidence(features, STANDARD, SIDE_MM, 0.002), 0.5, 3.0, sure_empty_p)


def test_a_sure_empty_call_stands_against_specks_but_unsure():
    specks = measured(300, largest=40, components=9)
    verdict = sure_judged(specks)
    assert verdict.cls == "empty" and verdict.confidence == 0.5 and "scattered in 9 pieces" in verdict.doubt
    assert "cnn said empty (p 0.90)" in verdict.doubt and not verdict.overruled
    # below the level, or with the level off, the same evidence makes the cell weak as before
    assert sure_judged(specks, verdict=CNN_EMPTY).cls == "weak"
    assert sure_judged(specks, sure_empty_p=0.0).cls == "weak"
    # a neighbour's leaf on the border is no doubt at all
    assert not sure_judged(measured(400, border_share=0.8)).doubt


def test_the_default_sure_level_keeps_a_fairly_sure_empty_call_but_not_the_issues_p_of_0_6():
    """At the default level an empty call at p 0.75 against specks stays empty, unsure (on rendered trays of the trained
    colours such cells were mostly empty); one at p 0.62, as the issue's real failure called seedlings empty, is weak."""
    level = ClassifierConfig().evidence_sure_empty_p
    specks = measured(300, offset_mm=14.0)
    fairly_sure = ("empty", 0.75, {"empty": 0.75, "weak": 0.15, "healthy": 0.1})
    kept = sure_judged(specks, sure_empty_p=level, verdict=fairly_sure)
    assert kept.cls == "empty" and kept.confidence == 0.5 and "off the cell centre" in kept.doubt
    assert sure_judged(specks, sure_empty_p=level, verdict=CNN_EMPTY).cls == "weak"


def test_a_healthy_leaf_measured_against_a_sure_empty_call_is_not_kept_on_trust():
    seedling = measured(540, largest=200, components=4, hue=33.0)
    verdict = sure_judged(seedling)
    # still a seedling (not called empty), but unsure: the operator's rule decides instead of a kept hole
    assert verdict.cls == "healthy" and verdict.confidence == 0.5 and "healthy by leaf area" in verdict.overruled
    assert "cnn said empty (p 0.90)" in verdict.doubt
    assert sure_judged(seedling, sure_empty_p=0.0).confidence > 0.6  # off: the leaf's own confidence
    assert not sure_judged(seedling, verdict=CNN_EMPTY).doubt  # an unsure CNN is overruled as before
    cotyledons = sure_judged(measured(40))  # weak by leaf area: culled either way, overruled as before
    assert cotyledons.cls == "weak" and not cotyledons.doubt and cotyledons.overruled


def test_on_leaves_of_the_trained_colours_a_healthy_leaf_against_any_empty_call_is_healthy_and_unsure():
    seedling = read_evidence(measured(540, largest=200, components=4), STANDARD, SIDE_MM, 0.002)
    doubted = combine("cnn", *CNN_EMPTY, seedling, 0.5, 3.0, 0.85, 0.0, True)  # p 0.62, below the sure level
    assert doubted.cls == "healthy" and doubted.confidence == 0.5 and "cnn said empty (p 0.62)" in doubted.doubt
    assert "healthy by leaf area, unsure" in doubted.overruled
    assert combine("cnn", *CNN_EMPTY, seedling, 0.5, 3.0, 0.85, 0.0, False).confidence > 0.6  # untrained colours: the leaf's
    cotyledons = read_evidence(measured(40), STANDARD, SIDE_MM, 0.002)  # weak by leaf area: culled either way, not doubted
    weak = combine("cnn", *CNN_EMPTY, cotyledons, 0.5, 3.0, 0.85, 0.0, True)
    assert weak.cls == "weak" and not weak.doubt and weak.overruled


def test_an_unsure_empty_call_on_leaves_of_an_untrained_colour_is_weak_and_unsure():
    unsure = ("empty", 0.55, {"empty": 0.55, "weak": 0.3, "healthy": 0.15})
    bare = read_evidence(measured(0), STANDARD, SIDE_MM, 0.002)
    verdict = combine("cnn", *unsure, bare, 0.5, 3.0, 0.0, 0.6)
    assert verdict.cls == "weak" and verdict.confidence == 0.5 and "not trained on" in verdict.doubt and verdict.overruled
    assert combine("cnn", *unsure, bare, 0.5, 3.0, 0.0, 0.0).cls == "empty"  # on a tray of trained colours (or off)
    assert combine("cnn", *CNN_SURE_EMPTY, bare, 0.5, 3.0, 0.0, 0.6).cls == "empty"  # a call above the level stands


def test_a_neighbours_leaf_on_the_border_leaves_an_empty_cell_empty():
    evidence, verdict = judged(measured(400, border_share=0.8))
    assert evidence.kind == UNCLEAR and evidence.on_border
    assert verdict.cls == "empty" and verdict.confidence == 0.62 and not verdict.doubt and not verdict.overruled


def test_a_healthy_class_on_bare_substrate_is_doubted_and_weak_agrees():
    evidence, verdict = judged(measured(0), CNN_HEALTHY)
    assert evidence.kind == BARE
    assert verdict.cls == "healthy" and verdict.confidence == 0.5 and "no leaf" in verdict.doubt
    weak = judged(measured(0), ("weak", 0.8, {"empty": 0.1, "weak": 0.8, "healthy": 0.1}))[1]
    assert weak.cls == "weak" and weak.confidence == 0.8 and not weak.doubt


def test_a_weak_call_on_a_plant_several_times_the_healthy_standard_is_doubted_not_overruled():
    cnn_weak = ("weak", 0.8, {"empty": 0.1, "weak": 0.8, "healthy": 0.1})

    def verdict_for(features, multiple=3.0):
        return combine("cnn", *cnn_weak, read_evidence(features, STANDARD, SIDE_MM, 0.002), 0.5, multiple)

    big = verdict_for(measured(540, largest=400, components=2, hue=24.0))  # 135 mm^2: 4.5 x the 30 mm^2 standard
    # still weak (culled): moss and stains measured as plants must not become kept holes; but unsure
    assert big.cls == "weak" and big.confidence == 0.5 and "4.5 x the healthy standard" in big.doubt and not big.overruled
    assert not verdict_for(measured(540, largest=400, components=2), multiple=0.0).doubt  # the switch
    assert not verdict_for(measured(180)).doubt  # 45 mm^2, 1.5 x: a weak call may stand
    assert not verdict_for(measured(540, largest=60, components=9)).doubt  # scattered: not a plant's shape


def test_on_leaves_outside_the_trained_colours_a_large_plant_called_weak_is_healthy_unsure():
    """Beyond the trained colours the CNN reads a healthy seedling's colour as weak (rendered red, purple and teal
    trays: 120 of 168 such cells healthy); unsure either way, so the operator's rule for unsure cells decides it."""
    cnn_weak = ("weak", 0.8, {"empty": 0.1, "weak": 0.8, "healthy": 0.1})

    def verdict_for(features, untrained=True):
        return combine("cnn", *cnn_weak, read_evidence(features, STANDARD, SIDE_MM, 0.002), 0.5, 3.0,
                       large_weak_healthy=untrained)

    big = verdict_for(measured(540, largest=400, components=2, hue=24.0))
    assert big.cls == "healthy" and big.confidence == 0.5 and big.probabilities["healthy"] > 0.9
    assert "4.5 x the healthy standard" in big.doubt and "not trained on" in big.overruled
    assert verdict_for(measured(540, largest=400, components=2, hue=24.0), untrained=False).cls == "weak"
    assert verdict_for(measured(180)) == verdict_for(measured(180), untrained=False)  # 1.5 x: the weak call stands
    moss = verdict_for(measured(540, largest=200, components=9, moss=0.6))  # a green film's specks: no plant
    assert moss.cls == "weak" and moss.confidence == 0.8


def test_a_tray_of_pale_large_plants_the_cnn_calls_weak_is_healthy_unsure_and_flagged():
    colour_blind = OneAnswerCnn("weak", {"empty": 0.1, "weak": 0.8, "healthy": 0.1})
    spec, plants, pale = DISC_SPEC, DISC_PLANTS, disc_tray(pale=True)
    analysis = analyse_tray(pale, spec, roi="full", method="cnn", cnn=colour_blind)
    assert [i for i, c in enumerate(analysis.cells) if c.cls == "healthy"] == sorted(plants)
    assert all(analysis.cells[i].confidence <= 0.5 and "healthy standard" in analysis.cells[i].doubt for i in plants)
    assert analysis.review.figures["large_weak_share"] == pytest.approx(len(plants) / 21, abs=1e-4)
    assert analysis.review.needed and "called weak by the CNN" in analysis.review.reason
    off = analyse_tray(pale, spec, roi="full", method="cnn", cnn=colour_blind,
                       config=build(ClassifierConfig, {"evidence_untrained_large_weak_healthy": False}))
    assert off.classes() == ["weak"] * 21 and off.review.figures["large_weak_share"] == pytest.approx(len(plants) / 21, abs=1e-4)
    green = analyse_tray(disc_tray(), spec, roi="full", method="cnn", cnn=colour_blind)  # trained colours: weak stands
    assert green.classes() == ["weak"] * 21


def test_the_threshold_method_doubts_leaf_area_that_is_moss_or_a_neighbours():
    features = measured(300, largest=60, components=8, moss=0.5)
    cls, confidence, probabilities = STANDARD.classify(features["leaf_area_mm2"])
    verdict = judged(features, (cls, confidence, probabilities), method="threshold")[1]
    assert verdict.cls == cls == "healthy" and verdict.confidence == 0.5 and "moss" in verdict.doubt
    plain = judged(measured(300), (cls, confidence, probabilities), method="threshold")[1]
    assert plain.confidence == confidence and not plain.doubt


DISC_SPEC = parse_tray_spec("21")
DISC_PLANTS = {i: 0.2 for i in range(0, 21, 2)}


def disc_tray(*, pale: bool = False) -> np.ndarray:
    """21 cells with a green disc in every other one; `pale`: the discs paler than any rendered training tray's leaves
    (saturation ~50 < 60)."""
    image = synthetic_tray(DISC_SPEC, 2.0, DISC_PLANTS)
    if pale:
        image[(image[..., 1] > 150) & (image[..., 0] < 110)] = (160, 200, 165)
    return image


def test_the_rule_on_a_whole_tray_and_its_switch():
    """A synthetic tray of green discs read by a cnn that calls every cell empty."""
    blind = OneAnswerCnn("empty", {"empty": 0.6, "weak": 0.25, "healthy": 0.15})
    spec, plants, image = DISC_SPEC, DISC_PLANTS, disc_tray()
    analysis = analyse_tray(image, spec, roi="full", method="cnn", cnn=blind)
    assert [i for i, c in enumerate(analysis.cells) if c.cls != "empty"] == sorted(plants)
    assert all(analysis.cells[i].overruled and analysis.cells[i].cls == "healthy" for i in plants)
    # green discs are leaves of the trained colours: there a leaf against the cnn's empty call is not kept on trust
    assert all(analysis.cells[i].confidence <= 0.5 and "cnn said empty (p 0.60)" in analysis.cells[i].doubt for i in plants)
    assert analysis.review.needed and "disagrees" in analysis.review.reason
    data = analysis.to_dict()
    assert data["cells"][0]["overruled"] and data["review"]["needed"] is True
    assert data["review"]["disagreement_share"] == pytest.approx(len(plants) / 21, abs=1e-4)
    off = analyse_tray(image, spec, roi="full", method="cnn", cnn=blind, config=build(ClassifierConfig, {"evidence_rule": False}))
    assert off.classes() == ["empty"] * 21
    kept = analyse_tray(image, spec, roi="full", method="cnn", cnn=blind, config=build(ClassifierConfig, {"evidence_doubt_healthy_leaf": False}))
    assert all(kept.cells[i].cls == "healthy" and kept.cells[i].confidence > 0.6 and not kept.cells[i].doubt for i in plants)


def test_a_sure_cnn_calling_a_whole_tray_empty_is_doubted_not_overruled_on_trust():
    """The same green discs read by a cnn sure of "empty" (p 0.9, past evidence_sure_empty_p): seedlings still, but
    unsure, so the operator's rule for unsure cells decides and the tray is held."""
    sure = OneAnswerCnn("empty", {"empty": 0.9, "weak": 0.06, "healthy": 0.04})
    spec, plants, image = DISC_SPEC, DISC_PLANTS, disc_tray()
    analysis = analyse_tray(image, spec, roi="full", method="cnn", cnn=sure)
    assert [i for i, c in enumerate(analysis.cells) if c.cls != "empty"] == sorted(plants)
    assert all(analysis.cells[i].confidence <= 0.5 and "cnn said empty (p 0.90)" in analysis.cells[i].doubt for i in plants)
    assert analysis.review.needed and "disagrees" in analysis.review.reason
    level_off = analyse_tray(image, spec, roi="full", method="cnn", cnn=sure,
                             config=build(ClassifierConfig, {"evidence_sure_empty_p": 0.0}))
    assert all(level_off.cells[i].cls == "healthy" and level_off.cells[i].confidence <= 0.5 for i in plants)  # trained colours
    trusting = analyse_tray(image, spec, roi="full", method="cnn", cnn=sure,
                            config=build(ClassifierConfig, {"evidence_sure_empty_p": 0.0, "evidence_doubt_healthy_leaf": False}))
    assert all(trusting.cells[i].cls == "healthy" and trusting.cells[i].confidence > 0.6 for i in plants)
    # leaves paler than any rendered training tray's: the cnn's "sure" is not trusted there, the leaf is, as with the
    # level off
    on_pale = analyse_tray(disc_tray(pale=True), spec, roi="full", method="cnn", cnn=sure)
    assert "paler" in on_pale.review.reason
    assert all(on_pale.cells[i].cls == "healthy" and on_pale.cells[i].confidence > 0.6 for i in plants)


def test_on_leaves_paler_than_any_trained_an_unsure_empty_call_is_weak_unsure_and_a_sure_one_stands():
    spec, image, pale = DISC_SPEC, disc_tray(), disc_tray(pale=True)
    bare = [i for i in range(21) if i not in DISC_PLANTS]
    unsure = OneAnswerCnn("empty", {"empty": 0.55, "weak": 0.3, "healthy": 0.15})
    on_pale = analyse_tray(pale, spec, roi="full", method="cnn", cnn=unsure)
    assert all(on_pale.cells[i].cls == "weak" and "not trained on" in on_pale.cells[i].doubt for i in bare)
    # the level is 0.7, above the host's cull.confidence_min (0.6): on such leaves a call at p 0.65 is no surer
    fairly_sure = OneAnswerCnn("empty", {"empty": 0.65, "weak": 0.2, "healthy": 0.15})
    assert all(analyse_tray(pale, spec, roi="full", method="cnn", cnn=fairly_sure).cells[i].cls == "weak" for i in bare)
    on_green = analyse_tray(image, spec, roi="full", method="cnn", cnn=unsure)  # the same call on trained colours
    assert all(on_green.cells[i].cls == "empty" and not on_green.cells[i].doubt for i in bare)
    sure = OneAnswerCnn("empty", {"empty": 0.9, "weak": 0.06, "healthy": 0.04})
    assert all(analyse_tray(pale, spec, roi="full", method="cnn", cnn=sure).cells[i].cls == "empty" for i in bare)
    off = analyse_tray(pale, spec, roi="full", method="cnn", cnn=unsure, config=build(ClassifierConfig, {"evidence_untrained_empty_p": 0.0}))
    assert all(off.cells[i].cls == "empty" for i in bare)


def test_a_tray_whose_large_plants_the_cnn_calls_weak_is_flagged_for_review():
    """A cnn that reads every plant as weak (as the shipped one may on leaves turned yellower than it was trained on)."""
    colour_blind = OneAnswerCnn("weak", {"empty": 0.1, "weak": 0.8, "healthy": 0.1})
    spec = parse_tray_spec("21")
    plants = {i: 0.2 for i in range(0, 21, 3)}
    analysis = analyse_tray(synthetic_tray(spec, 2.0, plants), spec, roi="full", method="cnn", cnn=colour_blind)
    doubted = [i for i, c in enumerate(analysis.cells) if "healthy standard" in c.doubt]
    assert doubted == sorted(plants) and all(analysis.cells[i].cls == "weak" for i in doubted)
    assert analysis.review.needed and "several times the healthy leaf area" in analysis.review.reason
    assert analysis.to_dict()["review"]["large_weak_share"] == pytest.approx(len(plants) / 21, abs=1e-4)
    off = analyse_tray(synthetic_tray(spec, 2.0, plants), spec, roi="full", method="cnn", cnn=colour_blind,
                       config=build(ClassifierConfig, {"evidence_large_weak_multiple": 0.0}))
    assert off.review.figures["large_weak_share"] == 0.0
    # the threshold method's doubted weak cells are moss or a neighbour's leaf, not large plants called weak
    mossy = [dataclasses.replace(c, cls="weak", doubt="weak by leaf area, but the leaf is moss") for c in analysis.cells]
    large = [dataclasses.replace(c, cls="weak", doubt=f"the cnn said weak, but measured a leaf, 4.0 {LARGE_PLANT_WORDS}")
             for c in analysis.cells]
    base = {"grid_mode": "fitted", "grid_reason": "", "cell_px": 120}
    assert review_tray(large, method="threshold", **base).figures["large_weak_share"] == 0.0
    assert review_tray(large, method="cnn", **base).figures["large_weak_share"] == 1.0
    assert review_tray(mossy, method="cnn", **base).figures["large_weak_share"] == 0.0  # other doubts are not counted


def test_review_is_not_needed_on_a_plain_tray_read_alike_by_both():
    spec = parse_tray_spec("21")
    analysis = analyse_tray(synthetic_tray(spec, 2.0, {i: 0.2 for i in range(21) if i % 5}), spec, roi="full")
    assert not analysis.review.needed and analysis.review.reason == ""
    assert analysis.to_dict()["review"]["disagreement_share"] == 0.0


def test_review_signals_each_flag_the_tray():
    spec = parse_tray_spec("21")
    cells = analyse_tray(synthetic_tray(spec, 2.0, {i: 0.2 for i in range(21) if i % 5}), spec, roi="full").cells
    base = {"method": "threshold", "grid_mode": "fitted", "grid_reason": ""}
    assert not review_tray(cells, cell_px=120, **base).needed
    assert "px the CNN holds for" in review_tray(cells, cell_px=30, **base).reason
    assert "nominal" in review_tray(cells, cell_px=120, method="threshold", grid_mode="nominal", grid_reason="").reason
    empty = analyse_tray(synthetic_tray(spec, 2.0, {0: 0.2}), spec, roi="full").cells
    assert "unusual" in review_tray(empty, cell_px=120, **base).reason


def test_the_trays_leaf_colour_is_that_of_most_of_its_leaf_not_of_most_leafy_cells():
    """Teal seedlings beside many empty cells with green specks of moss (rendered teal trays read so): the cells' plain
    median is the specks' green, in the trained range; weighted by leaf area the tray's leaves are teal, outside it."""
    specks = [{**measured(20, hue=50.0), "leaf_saturation": 120.0, "leaf_value": 90.0} for _ in range(30)]
    seedlings = [{**measured(900, hue=105.0), "leaf_saturation": 80.0, "leaf_value": 150.0} for _ in range(20)]
    bare = [measured(0) for _ in range(10)]
    hue, saturation, leafy = tray_leaf_colour(specks + seedlings + bare)
    assert (hue, saturation, leafy) == (105.0, 80.0, 50)
    assert not leaf_colour_trained(specks + seedlings + bare)
    assert leaf_colour_trained(specks * 2 + seedlings[:1] + bare)  # more green leaf (60 x 20 px) than teal (900 px)
    assert tray_leaf_colour(bare) == (0.0, 0.0, 0) and leaf_colour_trained(bare)


def test_a_tray_of_red_leaves_among_grey_green_ones_is_not_read_as_a_trained_colour():
    """Hue is a circle, and a red leaf is no trained colour however the medians fall: half the leaf area red (hue 172,
    saturation 126), half grey-green (hue 88, saturation 45) once read as hue 97 and saturation 68, inside the box."""
    red = [{**measured(400, hue=172.0), "leaf_saturation": 126.0, "leaf_value": 110.0} for _ in range(10)]
    grey_green = [{**measured(380, hue=88.0), "leaf_saturation": 45.0, "leaf_value": 150.0} for _ in range(10)]
    green = [{**measured(400, hue=50.0), "leaf_saturation": 110.0, "leaf_value": 120.0} for _ in range(40)]
    # as much red leaf as green, a little grey-green: on a line 0..180 the median is the grey-green between them
    assert tray_leaf_colour(red + green[:10] + grey_green[:5])[0] == 50.0
    assert tray_leaf_colour(red * 3 + green[:10])[0] == 172.0  # back on 0..180
    assert not leaf_colour_trained(red + grey_green + green)  # the medians are green, but 17 % of the leaf is red
    assert leaf_colour_trained(red[:1] + green)  # one red cell among 40 green ones: 2 % of the leaf
    review = analyse_tray(synthetic_tray(parse_tray_spec("21"), 2.0, {i: 0.2 for i in range(21)}), parse_tray_spec("21"),
                          roi="full").review
    assert review.figures["red_leaf_share"] == 0.0 and not review.needed


def test_a_picture_without_colour_is_refused_saying_so(cli, tmp_path):
    """A monochrome camera: the walls and leaves are found by colour, so the error names the colour, not the tray."""
    import cv2

    from classifier.errors import ImageError

    spec = parse_tray_spec("21")
    colour = synthetic_tray(spec, 2.0, {i: 0.2 for i in range(21) if i % 5})
    grey = cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)
    for picture in (grey, cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)):  # one channel, or three alike
        with pytest.raises(ImageError, match="no colour"):
            analyse_tray(picture, spec, roi="full")
    assert not analyse_tray(colour, spec, roi="full").review.needed
    path = tmp_path / "grey.jpg"
    cv2.imwrite(str(path), grey)
    done = cli("classify", str(path), "--tray", "21", "--roi", "full")
    assert done.returncode != 0 and "grey.jpg: the picture has no colour" in done.stderr and "Traceback" not in done.stderr


def test_a_region_given_by_hand_without_walls_is_split_on_its_nominal_grid():
    spec = parse_tray_spec("21")
    plants = {i: 0.2 for i in range(21) if i % 3}
    image = synthetic_tray(spec, 2.0, plants)
    never_walls = build(ClassifierConfig, {"min_grid_contrast": 100.0})
    analysis = analyse_tray(image, spec, roi="full", config=never_walls)
    assert analysis.grid_mode == "nominal" and "wall contrast" in analysis.grid_reason
    assert analysis.review.needed and "taken on trust" in analysis.review.reason
    assert [i for i, c in enumerate(analysis.cells) if c.cls != "empty"] == sorted(plants)
    assert analysis.to_dict()["grid"] == {"mode": "nominal", "reason": analysis.grid_reason}
    fitted = analyse_tray(image, spec, roi="full")
    assert fitted.grid_mode == "fitted" and fitted.grid_reason == ""
    # below the floor even a region given by hand is refused
    with pytest.raises(RoiError, match="no 3x7 tray grid"):
        analyse_tray(image, spec, roi="full", config=build(ClassifierConfig, {"min_grid_contrast": 100.0,
                                                                              "min_nominal_contrast": 100.0}))


@needs_photos
def test_the_pot_flat_is_classified_on_its_nominal_grid_and_flagged():
    """18 separate pots in a 3 x 6 flat, no shared walls: the region given by hand is split evenly."""
    labels = json.loads((REAL / "plantcv-tutorial-roi-brassica-18pot" / "labels.json").read_text())
    (tray,) = labels["trays"]
    image = read_image(REAL / "plantcv-tutorial-roi-brassica-18pot" / labels["image"])
    analysis = analyse_tray(image, real_spec(tray), roi=tray["roi"], config=ROSETTE_STANDARD)
    assert analysis.grid_mode == "nominal" and "wall contrast" in analysis.grid_reason
    assert analysis.review.needed and analysis.review.figures["cell_px"] < 70
    clear = [(c["row"], c["col"], c["class"]) for c in tray["cells"] if not c.get("borderline")]
    assert [analysis.cell(r, c).cls for r, c, _ in clear] == [cls for _, _, cls in clear]


@needs_photos
def test_the_real_pot_flat_with_its_leaves_turned_yellower_keeps_its_large_plants_healthy_unsure():
    """The pot flat (real, CC BY 4.0, Donald Danforth Plant Science Center) with every hue turned 8 towards yellow, as
    `bench real_shifts` does: its leaves (hue 21) lie outside the trained range, and the shipped CNN calls several of
    its large brassicas weak. Those are healthy, unsure now (weak, unsure with the switch off); the tray is held."""
    from bench.bench_real_shifts import SHIFTS
    from classifier.cnn.datasets import trays_from_labels
    from classifier.pipeline import cnn_classifier

    (tray,) = trays_from_labels(REAL / "plantcv-tutorial-roi-brassica-18pot" / "labels.json")
    image, roi = SHIFTS["hue_-8"](read_image(tray.image_path), tray.roi)
    cnn = cnn_classifier(None, ClassifierConfig())
    analyses = {switch: analyse_tray(image, tray.spec, roi=roi, method="cnn", cnn=cnn,
                                     config=build(ClassifierConfig, {"evidence_untrained_large_weak_healthy": switch}))
                for switch in (True, False)}
    large = [i for i, c in enumerate(analyses[True].cells) if LARGE_PLANT_WORDS in c.doubt]
    assert len(large) >= 3 and [analyses[False].cells[i].doubt != "" for i in large] == [True] * len(large)
    assert {analyses[True].cells[i].cls for i in large} == {"healthy"} and {analyses[False].cells[i].cls for i in large} == {"weak"}
    assert all(analyses[True].cells[i].confidence <= 0.5 for i in large)
    assert not leaf_colour_trained([c.features for c in analyses[True].cells]) and analyses[True].review.needed

    def right(analysis):
        return sum(analysis.cell(r, c).cls == label["class"] for (r, c), label in tray.truth.items() if not label.get("borderline"))

    assert right(analyses[True]) >= right(analyses[False]) + 3  # the flat's clear cells are all healthy


def test_cells_of_the_nominal_grid_match_the_spec_centres():
    spec = parse_tray_spec("50")
    image = synthetic_tray(spec, 2.0, {})
    analysis = analyse_tray(image, spec, roi="full", config=build(ClassifierConfig, {"min_grid_contrast": 100.0}))
    centres = np.array([c.centre_px for c in analysis.cells])
    scale = image.shape[1] / spec.outer_x_mm
    assert np.abs(centres - spec.centres_mm() * scale).max() < 0.02 * spec.pitch_x_mm * scale


def test_classify_command_says_when_the_grid_is_nominal_and_review_is_needed(cli, tmp_path):
    import cv2

    spec = parse_tray_spec("21")
    image = tmp_path / "flat.png"
    cv2.imwrite(str(image), synthetic_tray(spec, 2.0, {i: 0.2 for i in range(21) if i % 3}))
    config = tmp_path / "machine.toml"
    config.write_text('[classifier]\nmethod = "threshold"\nmin_grid_contrast = 100.0\n')
    result = cli("classify", str(image), "--tray", "21", "--roi", "full", "--config", str(config))
    assert result.returncode == 0, result.stderr
    assert "grid: nominal (no 3x7 tray grid in the region" in result.stdout
    assert "review needed: no 3x7 tray grid" in result.stdout
    data = json.loads(cli("classify", str(image), "--tray", "21", "--roi", "full", "--config", str(config), "--json").stdout)
    assert data["grid"]["mode"] == "nominal" and data["review"]["needed"] is True
    assert all("doubt" in c and "overruled" in c for c in data["cells"])
