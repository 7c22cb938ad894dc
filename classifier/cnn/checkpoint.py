"""Checkpoints: weights plus everything needed to use them without the training code's defaults.

A checkpoint is a plain dict (loaded with `weights_only=True`, so a file from elsewhere cannot run
code): format tag, model config, class names, input size, channel order and normalisation, the
hash of the data set it was trained on, and the training record.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch

from classifier.cnn.arch import ArchError, ModelConfig
from core.errors import UserError

FORMAT = "cullreplant-cnn/1"


class CheckpointError(UserError):
    """A checkpoint that is missing or not one of ours; the message names the file."""


@dataclass
class Checkpoint:
    model_config: ModelConfig
    state_dict: dict
    class_names: tuple[str, ...]
    input_size: int
    mean_bgr: tuple[float, float, float]
    std_bgr: tuple[float, float, float]
    dataset_sha256: str = ""
    training: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "model_config": self.model_config.to_dict(),
            "state_dict": self.state_dict,
            "class_names": list(self.class_names),
            "input_size": self.input_size,
            "channel_order": "BGR",
            "normalisation": {"mean": list(self.mean_bgr), "std": list(self.std_bgr), "scale": 1 / 255},
            "dataset_sha256": self.dataset_sha256,
            "training": self.training,
        }


def save_checkpoint(path: str | Path, checkpoint: Checkpoint) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(checkpoint.to_dict(), path)
    return path


def load_checkpoint(path: str | Path) -> Checkpoint:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"model {path}: file not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a foreign or damaged file
        raise CheckpointError(f"model {path}: not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"model {path}: not a cullreplant CNN checkpoint (format {FORMAT!r} expected)")
    try:
        norm = data["normalisation"]
        return Checkpoint(
            model_config=ModelConfig.from_dict(data["model_config"]),
            state_dict=data["state_dict"],
            class_names=tuple(data["class_names"]),
            input_size=int(data["input_size"]),
            mean_bgr=tuple(norm["mean"]),
            std_bgr=tuple(norm["std"]),
            dataset_sha256=data.get("dataset_sha256", ""),
            training=data.get("training", {}),
        )
    except (KeyError, TypeError, ArchError) as exc:
        raise CheckpointError(f"model {path}: incomplete checkpoint ({exc})") from None
