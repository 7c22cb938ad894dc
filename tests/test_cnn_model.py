"""The EfficientNet family from one stage table: published sizes, CBAM placements, stochastic depth."""

import pytest
import torch

from classifier.cnn.arch import B0_STAGES, CBAM_PLACES, ArchError, ModelConfig, parse_cbam, parse_stage, round_channels, variant
from classifier.cnn.layers import CBAM, ChannelGate, DropPath, MBConv, SqueezeExcite
from classifier.cnn.model import build_model, parameter_count


def test_b0_has_the_published_parameter_count():
    count = parameter_count(build_model(variant("b0", num_classes=1000)))
    assert abs(count - 5_288_548) / 5_288_548 < 0.005


def test_b7_scaled_table_matches_the_paper():
    config = variant("b7", num_classes=1000)
    stages = config.scaled_stages()
    assert config.scaled_stem == 64 and config.scaled_head == 2560
    assert [s.channels for s in stages] == [32, 48, 80, 160, 224, 384, 640]
    assert [s.repeats for s in stages] == [4, 7, 7, 10, 10, 13, 4]


@pytest.mark.slow
def test_b7_builds_with_the_published_count_and_runs_at_416():
    model = build_model(variant("b7", num_classes=1000)).eval()
    count = parameter_count(model)
    assert abs(count - 66_347_960) / 66_347_960 < 0.005
    with torch.inference_mode():
        out = model(torch.randn(1, 3, 416, 416))
    assert out.shape == (1, 1000) and torch.isfinite(out).all()


def test_channel_rounding_keeps_multiples_of_8_and_90_percent():
    for channels in (16, 24, 40, 80, 112, 192, 320, 1280):
        for width in (0.25, 0.35, 0.5, 1.1, 1.4, 1.8):
            rounded = round_channels(channels, width)
            assert rounded % 8 == 0 and rounded >= 0.9 * channels * width


def _count(model, kind):
    return sum(isinstance(m, kind) for m in model.modules())


@pytest.mark.parametrize("places", [(), ("replace_se",), ("after_se",), ("stem",), ("head",), ("stem", "head", "after_se")])
def test_cbam_sits_where_configured(places):
    config = variant("s2", resolution=48, cbam=places)
    model = build_model(config)
    blocks = sum(s.repeats for s in config.scaled_stages())
    in_blocks = blocks if {"replace_se", "after_se"} & set(places) else 0
    expected_cbam = in_blocks + ("stem" in places) + ("head" in places)
    assert _count(model, CBAM) == expected_cbam
    assert _count(model, SqueezeExcite) == (0 if "replace_se" in places else blocks)
    assert isinstance(model.stem_attention, CBAM) == ("stem" in places)
    assert isinstance(model.head_attention, CBAM) == ("head" in places)
    assert model(torch.randn(2, 3, 48, 48)).shape == (2, 3)


def test_cbam_channel_gate_sees_the_peak_that_se_averages_away():
    gate = ChannelGate(32, reduction=16)
    with torch.no_grad():  # a transparent MLP: hidden = relu(channel mean of the descriptor), out = hidden
        gate.mlp[0].weight.fill_(1 / 32)
        gate.mlp[0].bias.zero_()
        gate.mlp[2].weight.fill_(1.0)
        gate.mlp[2].bias.zero_()
    flat = torch.ones(1, 32, 8, 8)
    peaked = torch.zeros(1, 32, 8, 8)
    peaked[:, :, 0, 0] = 64.0  # same mean per channel, far higher max
    assert torch.allclose(flat.mean((2, 3)), peaked.mean((2, 3)))
    scale_flat = gate(flat) / flat
    scale_peaked = gate(peaked)[:, :, 0, 0] / 64.0
    assert not torch.allclose(scale_flat[:, :, 0, 0], scale_peaked, atol=1e-4)


def test_cbam_spatial_gate_weights_positions_differently():
    torch.manual_seed(0)
    cbam = CBAM(16).eval()
    x = torch.zeros(1, 16, 10, 10)
    x[:, :, 2:5, 2:5] = 3.0
    ratio = cbam(x + 1.0) / (x + 1.0)
    assert ratio.std(dim=(2, 3)).max() > 1e-3  # the gate is not one constant per channel


def test_drop_path_only_on_residual_blocks_rising_with_depth():
    config = variant("s1", drop_path=0.2)
    model = build_model(config)
    blocks = [m for m in model.blocks if isinstance(m, MBConv)]
    rates = [b.drop_path.rate for b in blocks if isinstance(b.drop_path, DropPath)]
    assert all(b.residual for b in blocks if isinstance(b.drop_path, DropPath))
    assert not any(isinstance(b.drop_path, DropPath) for b in blocks if not b.residual)
    assert rates == sorted(rates) and 0 < rates[-1] < 0.2
    model.eval()
    x = torch.randn(2, 3, 64, 64)
    assert torch.equal(model(x), model(x))


def test_bad_configurations_name_the_field():
    with pytest.raises(ArchError, match="exclude each other"):
        ModelConfig(cbam=("replace_se", "after_se"))
    with pytest.raises(ArchError, match="unknown place 'neck'"):
        ModelConfig(cbam=("neck",))
    with pytest.raises(ArchError, match="expected e.g."):
        parse_stage("ir_r2_k3_s2_c24")
    with pytest.raises(ArchError, match="unknown variant 'b9'"):
        variant("b9")
    assert parse_cbam("none") == () and parse_cbam("stem, head") == ("stem", "head")
    assert set(CBAM_PLACES) == {"replace_se", "after_se", "stem", "head"}


def test_config_round_trips_through_a_dict():
    config = variant("s1", cbam=("head",), num_classes=3)
    assert ModelConfig.from_dict(config.to_dict()) == config
    assert ModelConfig.from_dict(config.to_dict()).stages == B0_STAGES


def test_fusing_batch_norm_for_inference_keeps_the_outputs():
    from classifier.cnn.model import fuse_for_inference

    torch.manual_seed(0)
    model = build_model(variant("s2", resolution=48, cbam=("head", "stem")))
    model.train()
    for _ in range(3):  # move the running statistics away from their initial values
        model(torch.randn(4, 3, 48, 48))
    model.eval()
    x = torch.randn(3, 3, 48, 48)
    with torch.inference_mode():
        before = model(x)
        after = fuse_for_inference(model)(x)
    assert torch.allclose(before, after, atol=1e-4)
    assert _count(model, torch.nn.BatchNorm2d) == 2  # only the CBAM spatial gates' own BN stay
