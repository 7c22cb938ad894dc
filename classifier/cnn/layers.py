"""The building blocks: conv-BN-SiLU, squeeze-excitation, CBAM, drop path and MBConv.

BatchNorm uses momentum 0.01 and eps 1e-3 (TF's 0.99 / 1e-3, as in the published EfficientNets).
"""

from __future__ import annotations

import torch
from torch import nn

BN_MOMENTUM = 0.01
BN_EPS = 1e-3


def batch_norm(channels: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(channels, momentum=BN_MOMENTUM, eps=BN_EPS)


class ConvBnAct(nn.Sequential):
    """Convolution, batch norm, optional SiLU: the unit every EfficientNet layer is made of."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int = 1, stride: int = 1, groups: int = 1, act: bool = True):
        layers: list[nn.Module] = [
            nn.Conv2d(in_ch, out_ch, kernel, stride, padding=kernel // 2, groups=groups, bias=False),
            batch_norm(out_ch),
        ]
        if act:
            layers.append(nn.SiLU(inplace=True))
        super().__init__(*layers)


class SqueezeExcite(nn.Module):
    """Channel re-weighting from the global average (Hu et al.); squeeze width set by the block's input."""

    def __init__(self, channels: int, squeeze_channels: int):
        super().__init__()
        self.reduce = nn.Conv2d(channels, squeeze_channels, 1)
        self.act = nn.SiLU(inplace=True)
        self.expand = nn.Conv2d(squeeze_channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = x.mean((2, 3), keepdim=True)
        scale = self.expand(self.act(self.reduce(scale)))
        return x * scale.sigmoid()


class ChannelGate(nn.Module):
    """CBAM's channel attention: average- and max-pooled descriptors through one shared MLP, summed."""

    def __init__(self, channels: int, reduction: int = 16):
        super().__init__()
        hidden = max(1, channels // reduction)
        self.mlp = nn.Sequential(nn.Linear(channels, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        avg = self.mlp(x.mean((2, 3)))
        peak = self.mlp(x.amax((2, 3)))
        return x * (avg + peak).sigmoid()[:, :, None, None]


class SpatialGate(nn.Module):
    """CBAM's spatial attention: channel-wise max and mean, stacked, through a k x k conv with BN."""

    def __init__(self, kernel: int = 7):
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel, padding=kernel // 2, bias=False)
        self.bn = nn.BatchNorm2d(1, momentum=BN_MOMENTUM, eps=BN_EPS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = torch.cat((x.amax(1, keepdim=True), x.mean(1, keepdim=True)), dim=1)
        return x * self.bn(self.conv(pooled)).sigmoid()


class CBAM(nn.Sequential):
    """Convolutional block attention (Woo et al. 2018): channel gate first, then spatial gate."""

    def __init__(self, channels: int, reduction: int = 16, kernel: int = 7):
        super().__init__(ChannelGate(channels, reduction), SpatialGate(kernel))


class DropPath(nn.Module):
    """Stochastic depth: drop a residual branch for a whole sample while training."""

    def __init__(self, rate: float):
        super().__init__()
        self.rate = rate

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.rate == 0.0:
            return x
        keep = 1.0 - self.rate
        mask = x.new_empty((x.shape[0],) + (1,) * (x.ndim - 1)).bernoulli_(keep)
        return x * mask / keep

    def extra_repr(self) -> str:
        return f"rate={self.rate:.3f}"


class MBConv(nn.Module):
    """Mobile inverted bottleneck: [1x1 expand] -> depthwise k x k -> attention -> 1x1 project, residual when shapes match.

    `attention` is the module on the expanded tensor: SE, CBAM, SE followed by CBAM, or none. With
    expansion 1 there is no expansion conv (the B0 first stage's depthwise-separable block).
    """

    def __init__(self, in_ch: int, out_ch: int, *, kernel: int, stride: int, expand: int, attention: nn.Module, drop_path: float):
        super().__init__()
        mid = in_ch * expand
        self.expand = ConvBnAct(in_ch, mid, 1) if expand != 1 else nn.Identity()
        self.depthwise = ConvBnAct(mid, mid, kernel, stride, groups=mid)
        self.attention = attention
        self.project = ConvBnAct(mid, out_ch, 1, act=False)
        self.residual = stride == 1 and in_ch == out_ch
        self.drop_path = DropPath(drop_path) if self.residual and drop_path > 0 else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.project(self.attention(self.depthwise(self.expand(x))))
        if self.residual:
            out = self.drop_path(out) + x
        return out
