"""The evidence rule: a cell's final class is the classifier's, held against what the pipeline measured.

The CNN is trained on rendered trays. On a real tray of a look it never saw (pale yellow-green
leaves, a foam it does not know) it can call a plainly present seedling "empty" at p = 0.6, and
the host would pull it out. The leaf mask (excess green, Otsu, the pale second look) does not
depend on the training set, and on such trays it still finds the seedling; it fails elsewhere
(moss, algae specks and a neighbour's leaves reaching in look like leaf to it). So neither
overrules the other blindly. Each cell's measurements are read as one of three kinds of evidence:

- `plant`: a blob of at least `evidence_seedling_fraction` of the cell, in one piece or a few
  (the leaves of a cross parted by thin petioles; not scattered specks), centred (its centroid
  within `_OFFSET_MAX` of the cell side from the centre, where a seedling's stem is), mostly
  inside the cell (not a neighbour's leaf on the border ring), leaf-coloured (mean hue yellow
  through blue-green, 22..118, or the magenta to red of red and purple leaves, 125..179) and not
  moss-like (a green film with the leaf as its brighter specks);
- `bare`: next to no leaf (below the weak standard, i.e. nothing a camera resolves as a plant);
- `unclear`: anything else (a neighbour's leaf, moss or algae, specks, an off-colour stain).

Excess green hardly sees leaves of some plant colours (near-white chlorotic, teal or glaucous
blue-green: 2G-R-B is about 0 for them). So where the CNN says empty and the leaf mask shows no
plant, the pipeline takes last looks (classifier.pipeline._look_for_faint_leaves), each kept only
where it reads as `plant` here, else the cell's first measurements stand:

1. faint: a lower excess green (`evidence_faint_exg`);
2. chroma: what differs from the cell's own substrate in Lab chroma, in leaf hues
   (classifier.features.add_colour_leaves; teal, glaucous and blue-green leaves, red and purple ones);
3. pale: what is lighter than the substrate and faintly leaf-coloured (near-white chlorotic
   leaves; white perlite grains of a seedling's size look alike, hence weak at most).

Then, per cell (the `cnn` method; "sure" = the CNN's p of empty is at least `evidence_sure_empty_p` on a tray
whose leaves lie in the trained colour range (classifier.review.leaf_colour_trained: beyond it no call is sure),
"doubted" = confidence at most `evidence_doubt_confidence`):

| classifier says | evidence | final class | confidence | note |
|---|---|---|---|---|
| empty, any p | plant (leaf mask, or the chroma look), weak by leaf area | weak | the leaf-area one | `overruled` |
| empty, not sure, on leaves outside the trained colours | plant, healthy by leaf area | healthy | the leaf-area one | `overruled` |
| empty, sure, or any p on leaves of the trained colours | plant, healthy by leaf area | healthy | doubted | `doubt`, `overruled` |
| empty, not sure | unclear, not on the border | weak | doubted | `doubt`, `overruled` |
| empty, not sure | no plant, but the faint or the pale look finds one | weak | doubted | as above |
| empty, sure | unclear (or a faint or pale look's find), not on the border | empty | doubted | `doubt` |
| empty, below `evidence_untrained_empty_p`, on leaves outside the trained colours | anything else | weak | doubted | `doubt`, `overruled` |
| weak, on leaves of the trained colours | plant of at least `evidence_large_weak_multiple` x the healthy standard | weak | doubted | `doubt` |
| weak, on leaves outside them | plant of at least `evidence_large_weak_multiple` x the healthy standard | healthy | doubted | `doubt`, `overruled` |
| healthy | bare | healthy | doubted | `doubt` |
| anything else | | kept | kept | |

A CNN fairly sure of "empty" (p 0.7 and up; its p tops out near 0.93) is not overruled on unclear
evidence nor trusted blindly against a healthy-sized leaf: on rendered trays of the trained colours
most such cells are empty (algal specks, perlite clumps, a leaf off the centre, a substrate that passes
the leaf level when the tray's leaves are hardly green), so the class stays empty, or the leaf-area class
is doubted, and the operator's rule for unsure cells decides either way. Below it, where the issue's real
failure lay (seedlings called empty at p 0.6), unclear evidence makes the cell weak, unsure. On leaves of
a colour it was never trained on the reverse holds: an empty call it is unsure of is more often a seedling
it cannot see, so it is weak, unsure (the levels: docs/vision.md, "A sure empty", "An unsure empty" and "The untrained-colour level raised").
Where the leaves are of the trained colours the CNN is in its own domain: a healthy-sized leaf the mask finds
against its empty call, at any p, is more often moss, a label, a substrate that passes the leaf level or a
neighbour's leaf than a seedling, so it is healthy, unsure, never kept on the mask alone (a wrong keep is a hole
in the finished tray; a wrong cull costs one replant). Only on leaves the CNN was never trained on does the
leaf's class stand with its own confidence (the tray is held for review there anyway). There, too, a weak call against a
plant several times the healthy standard is more often a healthy seedling whose colour the CNN reads as weak than
moss or a stain (it learnt weak seedlings as small and often pale): healthy, unsure, so the operator's rule for unsure
cells decides it as it would have decided the weak, unsure one (docs/vision.md, "A large plant called weak").

With the threshold method the class is the leaf area itself; a weak or healthy class whose
leaf is `unclear` and moss-like or on the border keeps its class with a doubt. A doubted cell's
confidence sits below the host's `cull.confidence_min`, so the operator's rule for unsure cells
(`cull.unsure_action`) decides it, and the tray's review counts it. Weak is culled and replanted as
empty is, so "weak, unsure" never keeps a cell on doubtful evidence, and never culls a seedling as
empty without saying so.
"""

from __future__ import annotations

from dataclasses import dataclass

from classifier.features import RED_LEAF_HUES
from classifier.threshold import ThresholdStandard

PLANT, BARE, UNCLEAR = "plant", "bare", "unclear"
# in the doubt of a cell the CNN called weak that holds a plant several times the healthy standard (classifier.review)
LARGE_PLANT_WORDS = "x the healthy standard"

# A seedling is one blob, or a few (the leaves of a cross parted by thin petioles); an algal film's
# green specks are many, none holding most of the green.
_LARGEST_SHARE_MIN = 0.5
_FEW_COMPONENTS = 4
# A seedling's centroid is near the cell centre: weak ones lie up to 0.3 pitch out, by the wall
# (0.34 of the opening's side), and a leaning one further ...
_OFFSET_MAX = 0.4
# ... and most of its leaf lies off the cell's border ring, where a neighbour's leaves come in.
_BORDER_SHARE_MAX = 0.5
# Leaf hues (OpenCV 0..180): from the yellow of a chlorotic cotyledon (22, as the pale second look)
# through green to glaucous and teal blue-green, and a bluer teal under a cool cast (118); and the
# magenta to red of red and purple leaves (RED_LEAF_HUES, which only the chroma look finds: excess
# green is negative there); the orange-brown of peat and coir, perlite and foam stains lie outside.
_LEAF_HUE = (22.0, 118.0)
# Moss and algae: a green film over much of the cell, the "leaf" its scattered brighter specks.
_MOSS_SHARE_MIN = 0.25
_MOSS_LARGEST_SHARE_MAX = 0.5


@dataclass(frozen=True)
class CellEvidence:
    kind: str  # PLANT, BARE or UNCLEAR
    measured_cls: str  # the leaf-area class under the standard
    measured_confidence: float
    measured_probabilities: dict[str, float]
    why: str  # the measurement in words (what the operator reads in `doubt` / `overruled`)
    on_border: bool  # the leaf found is mostly on the border ring (a neighbour's)
    moss_like: bool
    healthy_multiple: float = 0.0  # measured leaf area / the healthy standard


@dataclass(frozen=True)
class Verdict:
    cls: str
    confidence: float
    probabilities: dict[str, float]
    doubt: str = ""
    overruled: str = ""


def read_evidence(features: dict[str, float], standard: ThresholdStandard, cell_side_mm: float,
                  seedling_fraction: float, *, faint: str = "") -> CellEvidence:
    """What the measurements of one cell say, with no classifier involved (`faint`: how a last
    look found the leaf that the leaf mask did not, e.g. below the tray's leaf level; such a leaf
    is unclear at best)."""
    cls, confidence, probabilities = standard.classify(features["leaf_area_mm2"])
    multiple = features["leaf_area_mm2"] / standard.healthy_mm2 if standard.healthy_mm2 > 0 else 0.0
    leaf_px = features["leaf_area_px"]
    fraction = features["leaf_fraction"]
    if features["leaf_area_mm2"] < standard.weak_mm2 or leaf_px == 0:
        return CellEvidence(BARE, cls, confidence, probabilities, "no leaf measured", False, False)
    largest_share = features["largest_component_px"] / leaf_px
    offset_share = features["centroid_offset_mm"] / cell_side_mm if cell_side_mm > 0 else 0.0
    on_border = features["border_leaf_share"] > _BORDER_SHARE_MAX
    moss_like = features.get("moss_fraction", 0.0) >= _MOSS_SHARE_MIN and largest_share < _MOSS_LARGEST_SHARE_MAX
    hue = features.get("leaf_hue", _LEAF_HUE[0])
    faults = [
        text
        for failed, text in (
            (features["largest_component_px"] < seedling_fraction * features["cell_area_px"],
             f"in {features['leaf_components']:.0f} specks, none the size of a seedling"),
            (largest_share < _LARGEST_SHARE_MIN and features["leaf_components"] > _FEW_COMPONENTS,
             f"scattered in {features['leaf_components']:.0f} pieces"),
            (offset_share > _OFFSET_MAX, "off the cell centre"),
            (on_border, "mostly on the cell border (a neighbour's leaf)"),
            (not (_LEAF_HUE[0] <= hue <= _LEAF_HUE[1] or RED_LEAF_HUES[0] <= hue), f"not leaf-coloured (hue {hue:.0f})"),
            (moss_like, f"in a green film over {features['moss_fraction']:.0%} of the cell (moss or algae)"),
            (bool(faint), faint),
        )
        if failed
    ]
    what = f"leaf of {fraction:.1%} of the cell"
    if faults:
        return CellEvidence(UNCLEAR, cls, confidence, probabilities, f"{what}, {', '.join(faults)}", on_border, moss_like, multiple)
    return CellEvidence(PLANT, cls, confidence, probabilities, f"a compact centred {what} (hue {hue:.0f})", False, False, multiple)


def combine(method: str, cls: str, confidence: float, probabilities: dict[str, float], evidence: CellEvidence,
            doubt_confidence: float, large_weak_multiple: float = 0.0, sure_empty_p: float = 0.0,
            unsure_empty_p: float = 0.0, doubt_healthy_leaf: bool = False, large_weak_healthy: bool = False) -> Verdict:
    """The final class of one cell (the table in the module docstring; `large_weak_multiple` 0: a weak call is never
    doubted; `sure_empty_p` 0: no empty call is sure enough to stand; `unsure_empty_p`: an empty call below it, with no
    plant measured, is weak, unsure: the pipeline sets it on trays of leaf colours the CNN was not trained on;
    `doubt_healthy_leaf`: a healthy leaf measured against any empty call is healthy, unsure: the pipeline sets it on
    trays of the trained colours; `large_weak_healthy`: a weak call against a plant of `large_weak_multiple` x the
    healthy standard is healthy, unsure, not weak, unsure: the pipeline sets it on trays of leaf colours the CNN was not
    trained on)."""
    doubted = min(confidence, doubt_confidence)
    if method != "cnn":
        if cls != "empty" and evidence.kind == UNCLEAR and (evidence.moss_like or evidence.on_border):
            return Verdict(cls, doubted, probabilities, doubt=f"{cls} by leaf area, but the {evidence.why}")
        return Verdict(cls, confidence, probabilities)
    said = f"the cnn said {cls} (p {confidence:.2f})"
    sure_empty = cls == "empty" and 0 < sure_empty_p <= confidence
    if cls == "empty" and evidence.kind == PLANT and evidence.measured_cls != "empty":
        overruled = f"{said}; measured {evidence.why}: {evidence.measured_cls} by leaf area"
        if (sure_empty or doubt_healthy_leaf) and evidence.measured_cls == "healthy":
            # kept on the leaf mask alone, a wrong "healthy" leaves a hole in the tray: unsure, so the
            # operator's rule decides (culled and replanted by default). On trays of the trained colours the
            # leaf mask's "healthy" against the CNN's empty is more often moss, a label or a neighbour's leaf
            # than a seedling at any p (docs/vision.md, "A healthy leaf against an empty call")
            return Verdict("healthy", min(evidence.measured_confidence, doubt_confidence), evidence.measured_probabilities,
                           doubt=f"{said}, but measured {evidence.why}", overruled=f"{overruled}, unsure")
        return Verdict(evidence.measured_cls, evidence.measured_confidence, evidence.measured_probabilities, overruled=overruled)
    if sure_empty and evidence.kind == UNCLEAR and not evidence.on_border:
        return Verdict(cls, doubted, probabilities, doubt=f"{said}, but measured {evidence.why}")
    if cls == "empty" and evidence.kind == UNCLEAR and not evidence.on_border:
        # leaf in the cell's own area that may be a seedling or moss: weak, which is culled and
        # replanted as an empty cell would be, never kept; and unsure
        return _weak_unsure(probabilities, doubted, f"{said}, but measured {evidence.why}",
                            f"{said}; weak, unsure: measured {evidence.why}")
    if cls == "empty" and confidence < unsure_empty_p:
        why = f"{said}, unsure, on leaves of a colour it was not trained on"
        return _weak_unsure(probabilities, doubted, why, f"{why}: weak, unsure")
    if (cls == "weak" and large_weak_multiple > 0 and evidence.kind == PLANT
            and evidence.healthy_multiple >= large_weak_multiple):
        # weak is culled: a plant several times the healthy standard called weak may be a healthy
        # seedling of a colour the CNN reads as weak (it learnt weak seedlings as small and often
        # pale); on the trained colours it is more often moss, a stain or a neighbour's leaf, so it
        # stays weak, unsure; beyond them more often a seedling, so it is healthy, unsure. Unsure either
        # way: the operator's rule for unsure cells decides it, not the class
        measured = f"measured {evidence.why}, {evidence.healthy_multiple:.1f} {LARGE_PLANT_WORDS}"
        if large_weak_healthy:
            return Verdict("healthy", doubted, evidence.measured_probabilities, doubt=f"{said}, but {measured}",
                           overruled=f"{said}; healthy, unsure: {measured}, on leaves of a colour it was not trained on")
        return Verdict(cls, doubted, probabilities, doubt=f"{said}, but {measured}")
    if cls == "healthy" and evidence.kind == BARE:
        # a kept cell with nothing in it would stay a hole; a weak one is culled as an empty one is
        return Verdict(cls, doubted, probabilities, doubt=f"{said}, but no leaf was measured in the cell")
    return Verdict(cls, confidence, probabilities)


def _weak_unsure(probabilities: dict[str, float], confidence: float, doubt: str, overruled: str) -> Verdict:
    return Verdict("weak", confidence, {**probabilities, "weak": max(probabilities.get("weak", 0.0), confidence)},
                   doubt=doubt, overruled=overruled)
