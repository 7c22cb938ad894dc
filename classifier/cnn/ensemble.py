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
        results = self.first.predict(cells_bgr)
        unsure = [i for i, (_, probs) in enumerate(results) if max(probs.values()) < self.second_opinion_below]
        if not unsure or len(self.members) == 1:
            return results
        total = sum(m.weight for m in self.members)
        mixed = {i: {k: self.members[0].weight * v for k, v in results[i][1].items()} for i in unsure}
        for member in self.members[1:]:
            for i, (_, probs) in zip(unsure, member.classifier.predict([cells_bgr[i] for i in unsure]), strict=True):
                for k, v in probs.items():
                    mixed[i][k] += member.weight * v
        for i, summed in mixed.items():
            probs = {k: v / total for k, v in summed.items()}
            results[i] = (max(probs, key=probs.get), probs)
        return results
