"""The ensemble manifest (classifier/cnn/ensemble.py): a second opinion only for the first model's unsure cells."""

import json

import numpy as np
import pytest

from classifier.cnn.checkpoint import CheckpointError
from classifier.cnn.ensemble import CellEnsemble, Member
from classifier.cnn.inference import CellClassifier


class Fixed:
    """A classifier that answers the probabilities it is given, per cell image's first pixel value."""

    class_names = ("empty", "weak", "healthy")
    input_size = 8
    checkpoint = None

    def __init__(self, table):
        self.table = table
        self.asked: list[int] = []

    def probabilities(self, batch):
        """The ensemble's entry: cells already stacked (N x 3 x S x S)."""
        keys = [int(b[0, 0, 0]) for b in batch]
        self.asked += keys
        return np.array([self.table[key] for key in keys], np.float32)

    def predict(self, cells):
        keys = [int(c[0, 0, 0]) for c in cells]
        self.asked += keys
        out = []
        for key in keys:
            probs = dict(zip(self.class_names, self.table[key], strict=True))
            out.append((max(probs, key=probs.get), probs))
        return out


def _cells(*keys):
    return [np.full((8, 8, 3), key, np.uint8) for key in keys]


def test_only_unsure_cells_are_asked_again_and_weighted():
    first = Fixed({1: (0.9, 0.05, 0.05), 2: (0.3, 0.4, 0.3)})
    second = Fixed({1: (0.0, 0.0, 1.0), 2: (0.9, 0.1, 0.0)})
    ensemble = CellEnsemble([Member(first, 0.7, "a.pt"), Member(second, 0.3, "b.pt")], second_opinion_below=0.6)
    (cls_sure, probs_sure), (cls_unsure, probs_unsure) = ensemble.predict(_cells(1, 2))
    assert second.asked == [2]  # the sure cell keeps the first model's answer without a second pass
    assert cls_sure == "empty" and probs_sure["empty"] == pytest.approx(0.9)
    assert probs_unsure["empty"] == pytest.approx(0.7 * 0.3 + 0.3 * 0.9)
    assert cls_unsure == "empty" and sum(probs_unsure.values()) == pytest.approx(1.0)


def test_stacked_cells_get_the_same_answer_and_a_member_of_another_size_its_own():
    """`cullreplant eval` holds cells already stacked at the first member's size (it crashed on a manifest before)."""
    first = Fixed({1: (0.9, 0.05, 0.05), 2: (0.3, 0.4, 0.3)})
    smaller = Fixed({1: (0.0, 0.0, 1.0), 2: (0.9, 0.1, 0.0)})
    smaller.input_size = 4
    sizes = []
    answer = smaller.probabilities
    smaller.probabilities = lambda batch: (sizes.append(batch.shape[-1]), answer(batch))[1]
    ensemble = CellEnsemble([Member(first, 0.7, "a.pt"), Member(smaller, 0.3, "b.pt")], second_opinion_below=0.6)
    stacked = np.stack(_cells(1, 2)).transpose(0, 3, 1, 2)
    from_stack = ensemble.probabilities(stacked)
    from_cells = [[p[c] for c in ensemble.class_names] for _, p in ensemble.predict(_cells(1, 2))]
    assert np.allclose(from_stack, from_cells)
    assert from_stack[1, 0] == pytest.approx(0.7 * 0.3 + 0.3 * 0.9)
    assert sizes == [4, 4]  # resized to its own input, from the stack and from the crops alike


def test_the_shipped_manifest_loads_through_the_one_loader(tmp_path):
    from pathlib import Path

    models = Path(__file__).resolve().parents[1] / "classifier" / "models"
    loaded = CellClassifier.load(models / "shipped.json")
    assert isinstance(loaded, CellEnsemble) and loaded.class_names == ("empty", "weak", "healthy")


@pytest.mark.parametrize("manifest, message", [
    ("not json", "not a manifest"),
    ({"members": [{"path": "x.pt"}]}, "not a manifest"),
    ({"members": [{"path": "x.pt", "weight": 0}]}, "weight must be > 0"),
    ({"members": [{"path": "x.pt", "weight": 1}], "second_opinion_below": 2}, "second_opinion_below 2.0 must lie in"),
])
def test_a_bad_manifest_is_one_clear_error(tmp_path, manifest, message):
    path = tmp_path / "bad.json"
    path.write_text(manifest if isinstance(manifest, str) else json.dumps(manifest))
    with pytest.raises(CheckpointError, match=message):
        CellClassifier.load(path)
