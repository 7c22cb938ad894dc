"""A second opinion for the cells the first network is unsure of.

The widened renderer's model (`looks.pt`) holds on leaf colours, substrates and trays the
previous one never saw, but on a few empty cells with a green film it is unsure and leans to
"present"; the previous model (`default.pt`, the standard look) is sure of those and wrong on
pale seedlings. A cell the first model calls with p below `second_opinion_below` is asked of
the others too and their probabilities are averaged by weight; every other cell keeps the first
model's answer, so the cost is one extra forward pass over the unsure cells only.

A manifest (JSON) names the members, relative to itself:
    {"members": [{"path": "looks.pt", "weight": 0.7}, {"path": "default.pt", "weight": 0.3}],
     "second_opinion_below": 0.6}
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from classifier.cnn.checkpoint import CheckpointError


@dataclass(frozen=True)
class Member:
    classifier: object  # CellClassifier
    weight: float
    name: str


class CellEnsemble:
    """The CellClassifier interface (predict, class_names, input_size, checkpoint) over several members."""

    def __init__(self, members: list[Member], second_opinion_below: float):
        if not members:
            raise CheckpointError("an ensemble needs at least one member")
        names = {m.classifier.class_names for m in members}
        if len(names) != 1:
            raise CheckpointError(f"ensemble members disagree on the classes: {sorted(names)}")
        self.members = members
        self.second_opinion_below = second_opinion_below
        self.first = members[0].classifier
        self.class_names = self.first.class_names
        self.input_size = self.first.input_size
        self.checkpoint = self.first.checkpoint  # what the records and the model card name: the first member's

    @classmethod
    def load(cls, path: str | Path) -> CellEnsemble:
        from classifier.cnn.inference import CellClassifier

        path = Path(path)
        try:
            manifest = json.loads(path.read_text())
            entries = manifest["members"]
            below = float(manifest.get("second_opinion_below", 0.6))
            members = [(str(e["path"]), float(e["weight"])) for e in entries]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CheckpointError(f"ensemble {path}: not a manifest of members with path and weight ({exc})") from None
        if not 0 < below <= 1:
            raise CheckpointError(f"ensemble {path}: second_opinion_below {below} must lie in (0, 1]")
        if any(weight <= 0 for _, weight in members):
            raise CheckpointError(f"ensemble {path}: every member's weight must be > 0")
        return cls([Member(CellClassifier.load(path.parent / p), w, Path(p).name) for p, w in members], below)

    def predict(self, cells_bgr: list[np.ndarray]) -> list[tuple[str, dict[str, float]]]:
        """The first member on every cell; the unsure cells' probabilities averaged by weight with the others'.
        The crops are resized once: a member with the first's input size is given the same stacked cells."""
        from classifier.cnn.inference import verdicts
        from classifier.cnn.preprocess import stack_cells

        if len(cells_bgr) == 0:
            return []
        return verdicts(self.probabilities(stack_cells(list(cells_bgr), self.input_size), cells_bgr), self.class_names)

    def probabilities(self, stacked: np.ndarray, cells_bgr: list[np.ndarray] | None = None) -> np.ndarray:
        """N x classes of cells already stacked at the first member's input size (what `cullreplant eval` holds); a
        member of another input size is given `cells_bgr` stacked at its own, or without them the stacked cells
        resized (one more interpolation)."""
        from classifier.cnn.preprocess import stack_cells

        probabilities = self.first.probabilities(stacked).astype(np.float64)
        unsure = np.flatnonzero(probabilities.max(1) < self.second_opinion_below)
        if len(unsure) and len(self.members) > 1:
            mixed = self.members[0].weight * probabilities[unsure]
            for member in self.members[1:]:
                size = member.classifier.input_size
                if size == self.input_size:
                    batch = stacked[unsure]
                else:
                    crops = [cells_bgr[i] for i in unsure] if cells_bgr is not None else [
                        np.ascontiguousarray(stacked[i].transpose(1, 2, 0)) for i in unsure]
                    batch = stack_cells(crops, size)
                mixed += member.weight * member.classifier.probabilities(batch).astype(np.float64)
            probabilities[unsure] = mixed / sum(m.weight for m in self.members)
        return probabilities

    def unsure_count(self, cells_bgr: list[np.ndarray]) -> int:
        """How many of these cells the first member would ask the others about (the second opinion's cost)."""
        from classifier.cnn.preprocess import stack_cells

        first = self.first.probabilities(stack_cells(list(cells_bgr), self.input_size))
        return int((first.max(1) < self.second_opinion_below).sum())
