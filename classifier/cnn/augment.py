"""Batched training augmentation in torch: flips, 90-degree turns, scale, shift, colour, brightness, blur, noise.

Colour is jittered hard (hue turns, saturation down to near-grey, gamma, white balance) so that the
network learns the seedlings' shape and size, not one green: real trays have leaves paler and
yellower, or bluer, than any renderer's palette.

A tray seen from above has no preferred orientation, so flips and quarter turns are free; scale
and shift stand for a different camera height and an imperfect grid fit; colour, brightness,
blur and noise for other lighting, lenses and compression. Scale stays modest because the size
of the leaves relative to the cell is what separates weak from healthy. Everything runs on whole
batches (one `grid_sample`, one grouped blur) from a seeded generator, so training is
reproducible and the 2-core machines spend their time in the network, not in Python loops.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class AugmentConfig:
    flips: bool = True
    rotate90: bool = True
    scale_min: float = 0.9
    scale_max: float = 1.1
    shift_fraction: float = 0.06
    brightness: float = 0.35  # multiplicative, +-
    contrast: float = 0.3
    saturation: float = 0.5
    channel_gain: float = 0.12  # white balance, per channel +-
    hue_deg: float = 25.0  # hue turned by up to this, +- (chroma rotated about the grey axis)
    gamma: tuple[float, float] = (0.7, 1.45)  # drawn log-uniformly
    desaturate_probability: float = 0.15  # share of the images made nearly grey (saturation 0..0.3)
    blur_probability: float = 0.3
    blur_sigma_max_px: float = 1.2
    noise_std: float = 0.02

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, stored: dict) -> AugmentConfig:
        """The augmentation a checkpoint records (`training["augment"]`). A field it lacks was not in the code
        that trained it, so it is off (OFF_WHEN_MISSING), not today's default: a fine-tune then keeps
        jittering as the model was trained, instead of with colour turns it never met."""
        known = {f.name for f in fields(cls)}
        values = {**OFF_WHEN_MISSING, **{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k in known}}
        return cls(**values)


# the augmentations added after the first checkpoints, and their neutral settings
OFF_WHEN_MISSING = {"hue_deg": 0.0, "gamma": (1.0, 1.0), "desaturate_probability": 0.0}


def _uniform(n: int, low: float, high: float, gen: torch.Generator) -> torch.Tensor:
    return low + (high - low) * torch.rand(n, generator=gen)


def geometric(x: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    n = x.shape[0]
    quarter = torch.randint(0, 4 if cfg.rotate90 else 1, (n,), generator=gen).float() * (math.pi / 2)
    flip = torch.where(torch.rand(n, generator=gen) < 0.5, -1.0, 1.0) if cfg.flips else torch.ones(n)
    # zoom out (scale > 1 shows more of the surroundings) and in
    scale = torch.exp(_uniform(n, math.log(cfg.scale_min), math.log(cfg.scale_max), gen))
    cos, sin = torch.cos(quarter) * scale, torch.sin(quarter) * scale
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0], theta[:, 0, 1] = cos * flip, -sin
    theta[:, 1, 0], theta[:, 1, 1] = sin * flip, cos
    theta[:, :, 2] = _uniform(2 * n, -2 * cfg.shift_fraction, 2 * cfg.shift_fraction, gen).view(n, 2)
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="reflection", align_corners=False)


# BGR -> (luma, two chroma axes) of YIQ; turning the chroma plane turns the hue
_BGR_TO_YIQ = torch.tensor([[0.114, 0.587, 0.299], [-0.322, -0.274, 0.596], [0.312, -0.523, 0.211]])
_YIQ_TO_BGR = torch.linalg.inv(_BGR_TO_YIQ)


def hue_turn(x: torch.Tensor, degrees: torch.Tensor) -> torch.Tensor:
    """x: N x 3 (BGR) x H x W; each image's hue turned by its angle, luma kept."""
    cos, sin = torch.cos(torch.deg2rad(degrees)), torch.sin(torch.deg2rad(degrees))
    turn = torch.zeros(len(degrees), 3, 3)
    turn[:, 0, 0] = 1.0
    turn[:, 1, 1], turn[:, 1, 2], turn[:, 2, 1], turn[:, 2, 2] = cos, -sin, sin, cos
    matrix = _YIQ_TO_BGR @ turn @ _BGR_TO_YIQ  # N x 3 x 3
    return torch.einsum("nij,njhw->nihw", matrix, x)


def photometric(x: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    n = x.shape[0]
    shape = (n, 1, 1, 1)
    if cfg.hue_deg > 0:
        x = hue_turn(x, _uniform(n, -cfg.hue_deg, cfg.hue_deg, gen))
    gray = x.mean(1, keepdim=True)
    saturation = _uniform(n, 1 - cfg.saturation, 1 + cfg.saturation, gen)
    grey_ish = torch.rand(n, generator=gen) < cfg.desaturate_probability
    saturation = torch.where(grey_ish, _uniform(n, 0.0, 0.3, gen), saturation).view(shape)
    x = gray + (x - gray) * saturation
    low, high = cfg.gamma
    if (low, high) != (1.0, 1.0):
        x = x.clamp(1e-4, 1.0) ** torch.exp(_uniform(n, math.log(low), math.log(high), gen)).view(shape)
    mean = x.mean((1, 2, 3), keepdim=True)
    contrast = _uniform(n, 1 - cfg.contrast, 1 + cfg.contrast, gen).view(shape)
    x = mean + (x - mean) * contrast
    brightness = _uniform(n, 1 - cfg.brightness, 1 + cfg.brightness, gen).view(shape)
    gains = _uniform(3 * n, 1 - cfg.channel_gain, 1 + cfg.channel_gain, gen).view(n, 3, 1, 1)
    return x * brightness * gains


def blur(x: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Gaussian blur with a per-sample sigma (0 for the samples left sharp), one grouped convolution."""
    n, c, h, w = x.shape
    radius = max(1, math.ceil(2 * cfg.blur_sigma_max_px))
    sigma = _uniform(n, 0.3, cfg.blur_sigma_max_px, gen)
    sharp = torch.rand(n, generator=gen) >= cfg.blur_probability
    offsets = torch.arange(-radius, radius + 1, dtype=x.dtype)
    kernel = torch.exp(-0.5 * (offsets[None, :] / sigma[:, None]) ** 2)
    kernel[sharp] = (offsets == 0).to(x.dtype)
    kernel = (kernel / kernel.sum(1, keepdim=True)).repeat_interleave(c, 0)  # (n*c, k)
    flat = F.pad(x.reshape(1, n * c, h, w), (radius, radius, radius, radius), mode="reflect")
    flat = F.conv2d(flat, kernel.view(n * c, 1, 1, -1), groups=n * c)
    flat = F.conv2d(flat, kernel.view(n * c, 1, -1, 1), groups=n * c)
    return flat.view(n, c, h, w)


def augment(x: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """x: N x 3 x H x W float in [0, 1] -> augmented, same shape, clamped to [0, 1]."""
    x = geometric(x, cfg, gen)
    x = photometric(x, cfg, gen)
    if cfg.blur_probability > 0:
        x = blur(x, cfg, gen)
    if cfg.noise_std > 0:
        x = x + cfg.noise_std * torch.randn(x.shape, generator=gen)
    return x.clamp_(0.0, 1.0)
