"""The host's classifier: a tray's cell images in, one batched forward pass, class and probabilities out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from classifier.cnn.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from classifier.cnn.model import EfficientNet, build_model, fuse_for_inference
from classifier.cnn.preprocess import stack_cells

TRAIN_HINT = (
    "train one with `cullreplant dataset scenes OUT` and `cullreplant train OUT --out MODEL.pt` "
    "(see classifier/models/MODEL_CARD.md), or point classifier.model_path at an existing checkpoint"
)


class ModelNotFoundError(CheckpointError):
    """No checkpoint at the configured path; the message says how to train one."""


def normalise(batch_u8: np.ndarray | torch.Tensor, mean_bgr, std_bgr) -> torch.Tensor:
    """N x 3 x H x W uint8 BGR -> float network input."""
    return normalise_unit(torch.as_tensor(batch_u8).float().div_(255.0), mean_bgr, std_bgr)


def normalise_unit(x: torch.Tensor, mean_bgr, std_bgr) -> torch.Tensor:
    """N x 3 x H x W float BGR in [0, 1] -> float network input."""
    mean = torch.tensor(mean_bgr, dtype=x.dtype).view(1, 3, 1, 1)
    std = torch.tensor(std_bgr, dtype=x.dtype).view(1, 3, 1, 1)
    return (x - mean) / std


class CellClassifier:
    """Loaded once per process; `predict` is called once per tray."""

    def __init__(self, model: EfficientNet, checkpoint: Checkpoint):
        # folded batch norm and channels-last: the same outputs, about a third less CPU time
        self.model = fuse_for_inference(model).to(memory_format=torch.channels_last)
        self.checkpoint = checkpoint
        self.class_names: tuple[str, ...] = checkpoint.class_names
        self.input_size: int = checkpoint.input_size

    @classmethod
    def load(cls, path: str | Path) -> CellClassifier:
        """A checkpoint (.pt), or an ensemble manifest (.json: classifier/cnn/ensemble.py)."""
        path = Path(path)
        if not path.exists():
            raise ModelNotFoundError(f"model {path}: file not found; {TRAIN_HINT}")
        if path.suffix == ".json":
            from classifier.cnn.ensemble import CellEnsemble

            return CellEnsemble.load(path)
        checkpoint = load_checkpoint(path)
        return cls.from_checkpoint(checkpoint)

    @classmethod
    def from_checkpoint(cls, checkpoint: Checkpoint) -> CellClassifier:
        model = build_model(checkpoint.model_config)
        try:
            model.load_state_dict(checkpoint.state_dict)
        except RuntimeError as exc:
            raise CheckpointError(f"checkpoint weights do not fit its model config: {str(exc).splitlines()[0]}") from None
        return cls(model, checkpoint)

    def logits(self, batch_u8: np.ndarray) -> torch.Tensor:
        x = normalise(batch_u8, self.checkpoint.mean_bgr, self.checkpoint.std_bgr).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            return self.model(x)

    def probabilities(self, batch_u8: np.ndarray) -> np.ndarray:
        """N x classes softmax of cells already stacked at the input size (`stack_cells`): an ensemble resizes once."""
        if len(batch_u8) == 0:
            return np.zeros((0, len(self.class_names)), np.float32)
        return self.logits(batch_u8).softmax(1).numpy()

    def predict(self, cells_bgr: list[np.ndarray]) -> list[tuple[str, dict[str, float]]]:
        """One (class, {class: probability}) per cell, in order, from a single forward pass."""
        if len(cells_bgr) == 0:
            return []
        return verdicts(self.probabilities(stack_cells(list(cells_bgr), self.input_size)), self.class_names)


def verdicts(probabilities: np.ndarray, class_names: tuple[str, ...]) -> list[tuple[str, dict[str, float]]]:
    """(class, {class: probability}) per row of an N x classes array."""
    best = probabilities.argmax(1).tolist()
    return [(class_names[b], dict(zip(class_names, row, strict=True))) for b, row in zip(best, probabilities.tolist(), strict=True)]
