"""EfficientNet as data: one stage table, compound scaling, and where CBAM sits.

Every variant (B0-B7 and the small CPU variants below B0) is the same B0 stage table scaled by
width, depth and resolution (Tan & Le 2019); `model.build_model` is the only builder, so a
variant is a row of `VARIANTS`, never code. Stage strings use timm's notation
(`ir_r2_k3_s2_e6_c24`: inverted residual, 2 repeats, 3x3 kernel, stride 2, expansion 6, 24
channels) so they can be checked against the published tables.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

from core.errors import UserError

B0_STAGES: tuple[str, ...] = (
    "ds_r1_k3_s1_e1_c16",
    "ir_r2_k3_s2_e6_c24",
    "ir_r2_k5_s2_e6_c40",
    "ir_r3_k3_s2_e6_c80",
    "ir_r3_k5_s1_e6_c112",
    "ir_r4_k5_s2_e6_c192",
    "ir_r1_k3_s1_e6_c320",
)

# Where CBAM (Woo et al. 2018) may sit. "replace_se" and "after_se" apply to every MBConv block.
CBAM_PLACES: tuple[str, ...] = ("replace_se", "after_se", "stem", "head")

# name: (width, depth, resolution, dropout). B0-B7 from the paper; the s-variants are below B0
# for the 2-core CPU default (sub-B0 width/resolution is allowed by the issue).
VARIANTS: dict[str, tuple[float, float, int, float]] = {
    "b0": (1.0, 1.0, 224, 0.2),
    "b1": (1.0, 1.1, 240, 0.2),
    "b2": (1.1, 1.2, 260, 0.3),
    "b3": (1.2, 1.4, 300, 0.3),
    "b4": (1.4, 1.8, 380, 0.4),
    "b5": (1.6, 2.2, 456, 0.4),
    "b6": (1.8, 2.6, 528, 0.5),
    "b7": (2.0, 3.1, 600, 0.5),
    "s1": (0.5, 0.5, 96, 0.1),
    "s2": (0.35, 0.35, 64, 0.1),
}

_BLOCK_RE = re.compile(r"^(ds|ir)_r(\d+)_k(\d+)_s(\d+)_e(\d+)_c(\d+)$")


class ArchError(UserError):
    """A model configuration that cannot be built; the message names the field."""


@dataclass(frozen=True)
class StageSpec:
    """One stage of MBConv blocks before scaling."""

    kind: str  # "ds" (depthwise separable, no expansion conv) or "ir" (inverted residual)
    repeats: int
    kernel: int
    stride: int
    expand: int
    channels: int


def parse_stage(text: str) -> StageSpec:
    match = _BLOCK_RE.match(text)
    if not match:
        raise ArchError(f"stage {text!r}: expected e.g. 'ir_r2_k3_s2_e6_c24' (kind ds|ir, repeats, kernel, stride, expand, channels)")
    kind, *numbers = match.groups()
    repeats, kernel, stride, expand, channels = (int(n) for n in numbers)
    if kernel % 2 == 0 or stride not in (1, 2) or repeats < 1 or channels < 1 or expand < 1:
        raise ArchError(f"stage {text!r}: kernel must be odd, stride 1 or 2, repeats/channels/expand >= 1")
    if kind == "ds" and expand != 1:
        raise ArchError(f"stage {text!r}: a depthwise-separable stage has expansion 1")
    return StageSpec(kind, repeats, kernel, stride, expand, channels)


def round_channels(channels: float, width: float, divisor: int = 8) -> int:
    """Scale by width and round to a multiple of `divisor`, never below 90% of the unrounded value."""
    scaled = channels * width
    rounded = max(divisor, int(scaled + divisor / 2) // divisor * divisor)
    if rounded < 0.9 * scaled:
        rounded += divisor
    return int(rounded)


def round_repeats(repeats: int, depth: float) -> int:
    return int(math.ceil(repeats * depth))


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a network; stored in every checkpoint."""

    stages: tuple[str, ...] = B0_STAGES
    width: float = 1.0
    depth: float = 1.0
    resolution: int = 224
    dropout: float = 0.2
    drop_path: float = 0.2
    stem_channels: int = 32
    head_channels: int = 1280
    se_ratio: float = 0.25
    num_classes: int = 3
    in_channels: int = 3
    cbam: tuple[str, ...] = ()
    cbam_reduction: int = 16
    cbam_kernel: int = 7
    bn_momentum: float = 0.01  # PyTorch convention (TF's 0.99); short test runs use more
    name: str = ""

    def __post_init__(self) -> None:
        for stage in self.stages:
            parse_stage(stage)
        if not self.stages:
            raise ArchError("stages: at least one stage is needed")
        unknown = [p for p in self.cbam if p not in CBAM_PLACES]
        if unknown:
            raise ArchError(f"cbam: unknown place {unknown[0]!r}; places are {', '.join(CBAM_PLACES)}")
        if "replace_se" in self.cbam and "after_se" in self.cbam:
            raise ArchError("cbam: 'replace_se' and 'after_se' exclude each other (CBAM either replaces SE or follows it)")
        if not (0 < self.width <= 8 and 0 < self.depth <= 8):
            raise ArchError("width and depth must lie in (0, 8]")
        if not 16 <= self.resolution <= 1024:
            raise ArchError(f"resolution {self.resolution}: must lie in 16 .. 1024 px")
        if not (0 <= self.dropout < 1 and 0 <= self.drop_path < 1 and 0 <= self.se_ratio <= 1 and 0 < self.bn_momentum <= 1):
            raise ArchError("dropout and drop_path must lie in [0, 1), se_ratio in [0, 1], bn_momentum in (0, 1]")
        if self.num_classes < 1 or self.in_channels < 1 or self.cbam_reduction < 1 or self.cbam_kernel % 2 == 0:
            raise ArchError("num_classes, in_channels, cbam_reduction >= 1 and an odd cbam_kernel are required")

    # --- the scaled network ------------------------------------------------------------
    def scaled_stages(self) -> list[StageSpec]:
        return [
            dataclasses.replace(s, repeats=round_repeats(s.repeats, self.depth), channels=round_channels(s.channels, self.width))
            for s in map(parse_stage, self.stages)
        ]

    @property
    def scaled_stem(self) -> int:
        return round_channels(self.stem_channels, self.width)

    @property
    def scaled_head(self) -> int:
        return round_channels(self.head_channels, self.width)

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["stages"] = list(self.stages)
        data["cbam"] = list(self.cbam)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> ModelConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ArchError(f"model config: unknown field {unknown[0]!r}")
        values = dict(data)
        for key in ("stages", "cbam"):
            if key in values:
                values[key] = tuple(values[key])
        return cls(**values)


def variant(name: str, **overrides) -> ModelConfig:
    """A row of `VARIANTS` as a `ModelConfig`, with any field overridden (e.g. num_classes, cbam)."""
    key = name.lower()
    if key not in VARIANTS:
        raise ArchError(f"unknown variant {name!r}; variants are {', '.join(VARIANTS)}")
    width, depth, resolution, dropout = VARIANTS[key]
    values = dict(width=width, depth=depth, resolution=resolution, dropout=dropout, name=key)
    values.update(overrides)
    return ModelConfig(**values)


def parse_cbam(text: str) -> tuple[str, ...]:
    """'none' or a comma-separated list of places, for the command line."""
    text = text.strip().lower()
    if text in ("", "none"):
        return ()
    return tuple(p.strip() for p in text.split(",") if p.strip())
