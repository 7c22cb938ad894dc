"""The one builder: a `ModelConfig` (the scaled stage table) in, an `nn.Module` out."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from classifier.cnn.arch import ModelConfig
from classifier.cnn.layers import CBAM, ConvBnAct, MBConv, SqueezeExcite


def _block_attention(config: ModelConfig, channels: int, in_ch: int) -> nn.Module:
    """What sits on an MBConv's expanded tensor, by the configured CBAM placement."""
    parts: list[nn.Module] = []
    if "replace_se" not in config.cbam and config.se_ratio > 0:
        parts.append(SqueezeExcite(channels, max(1, int(in_ch * config.se_ratio))))
    if "replace_se" in config.cbam or "after_se" in config.cbam:
        parts.append(CBAM(channels, config.cbam_reduction, config.cbam_kernel))
    if not parts:
        return nn.Identity()
    return parts[0] if len(parts) == 1 else nn.Sequential(*parts)


class EfficientNet(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        stem = config.scaled_stem
        self.stem = ConvBnAct(config.in_channels, stem, 3, 2)
        self.stem_attention = CBAM(stem, config.cbam_reduction, config.cbam_kernel) if "stem" in config.cbam else nn.Identity()
        stages = config.scaled_stages()
        total_blocks = sum(s.repeats for s in stages)
        blocks: list[nn.Module] = []
        in_ch = stem
        for stage in stages:
            for i in range(stage.repeats):
                rate = config.drop_path * len(blocks) / total_blocks
                blocks.append(
                    MBConv(
                        in_ch,
                        stage.channels,
                        kernel=stage.kernel,
                        stride=stage.stride if i == 0 else 1,
                        expand=stage.expand,
                        attention=_block_attention(config, in_ch * stage.expand, in_ch),
                        drop_path=rate,
                    )
                )
                in_ch = stage.channels
        self.blocks = nn.Sequential(*blocks)
        head = config.scaled_head
        self.head = ConvBnAct(in_ch, head, 1)
        self.head_attention = CBAM(head, config.cbam_reduction, config.cbam_kernel) if "head" in config.cbam else nn.Identity()
        self.dropout = nn.Dropout(config.dropout)
        self.classifier = nn.Linear(head, config.num_classes)
        self._init_weights()

    def _init_weights(self) -> None:
        for module in self.modules():
            if isinstance(module, nn.BatchNorm2d):
                module.momentum = self.config.bn_momentum
            elif isinstance(module, nn.Conv2d):
                fan_out = module.kernel_size[0] * module.kernel_size[1] * module.out_channels // module.groups
                nn.init.normal_(module.weight, 0.0, math.sqrt(2.0 / fan_out))
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
            elif isinstance(module, nn.Linear):
                bound = 1.0 / math.sqrt(module.in_features)
                nn.init.uniform_(module.weight, -bound, bound)
                nn.init.zeros_(module.bias)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        x = self.stem_attention(self.stem(x))
        return self.head_attention(self.head(self.blocks(x)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.features(x).mean((2, 3))
        return self.classifier(self.dropout(pooled))


def build_model(config: ModelConfig) -> EfficientNet:
    return EfficientNet(config)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def fuse_for_inference(model: EfficientNet) -> EfficientNet:
    """Fold every conv's batch norm into the conv (eval mode only): the same outputs, ~15% less CPU time."""
    model.eval()
    for module in model.modules():
        if isinstance(module, ConvBnAct) and isinstance(module[1], nn.BatchNorm2d):
            module[0] = fuse_conv_bn_eval(module[0], module[1])
            module[1] = nn.Identity()
    return model
