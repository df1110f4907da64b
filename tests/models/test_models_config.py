from pathlib import Path

import pytest
import torch
import yaml

from macarons_config.errors import ConfigError
from models.blocks import count_parameters
from models.config import DepthNetConfig, ModelsConfig, OccupancyNetConfig
from models.coverage_net import CoverageNet
from models.depth_net import DepthNet
from models.geometry import intrinsics
from models.occupancy_net import OccupancyNet

PRESETS = Path(__file__).resolve().parents[2] / "conf" / "preset"


def preset(name):
    document = yaml.safe_load((PRESETS / f"{name}.yaml").read_text())
    return ModelsConfig.from_dict(document["models"]), document["camera"]


def test_bad_values_name_their_key():
    with pytest.raises(ConfigError, match="models.depth.d_max"):
        DepthNetConfig.from_dict({"d_min": 1.0, "d_max": 0.5})
    with pytest.raises(ConfigError, match="models.depth.num_planes"):
        DepthNetConfig.from_dict({"num_planes": "many"})
    with pytest.raises(ConfigError, match="models.occupancy.bogus"):
        OccupancyNetConfig.from_dict({"bogus": 1})
    with pytest.raises(ConfigError, match="models.occupancy.local_width"):
        OccupancyNetConfig.from_dict({"local_width": 30, "local_heads": 4})
    with pytest.raises(ConfigError, match="models.coverage.sh_degrees"):
        ModelsConfig.from_dict({"coverage": {"sh_degrees": 4}})
    with pytest.raises(ConfigError, match="models.depth"):
        ModelsConfig.from_dict({"depth": 3})
    with pytest.raises(ConfigError, match="models.depth.decoder_channels"):
        DepthNetConfig.from_dict({"decoder_channels": [1, 2]})


def test_paper_parameter_counts_match_the_reference():
    cfg, _ = preset("paper")
    # REFERENCE.md: ~14.4 M depth, ~2.3 M occupancy, ~1.4 M coverage.
    assert abs(count_parameters(DepthNet(cfg.depth)) / 1e6 - 14.4) < 0.15
    assert abs(count_parameters(OccupancyNet(cfg.occupancy)) / 1e6 - 2.3) < 0.1
    assert abs(count_parameters(CoverageNet(cfg.coverage)) / 1e6 - 1.4) < 0.1


@pytest.mark.parametrize("name", ["tiny", "cpu", "paper"])
def test_shapes_and_dtypes_for_every_preset(name):
    cfg, camera = preset(name)
    height, width = camera["height"], camera["width"]
    torch.manual_seed(0)
    with torch.no_grad():
        depth_net = DepthNet(cfg.depth).eval()
        m = cfg.depth.num_sources
        poses = torch.eye(4).expand(1, m + 1, 4, 4).clone()
        poses[0, 1:, 0, 3] = torch.linspace(0.01, 0.02, m)
        out = depth_net(torch.rand(1, 3, height, width), torch.rand(1, m, 3, height, width),
                        poses[:, 0], poses[:, 1:], intrinsics(height, width, batch_shape=(1,)))
        assert out.depth.shape == (1, 1, height, width) and out.depth.dtype == torch.float32
        assert len(out.disparities) == 4 and out.disparities[0].shape == (1, 1, height, width)
        for s in range(1, 4):
            assert out.disparities[s].shape[-2] == pytest.approx(height / 2 ** s, abs=1)
        assert out.cost.shape == (1, cfg.depth.num_planes, (height + 3) // 4, (width + 3) // 4)
        assert (out.depth >= cfg.depth.d_min * 0.999).all()
        assert (out.depth <= cfg.depth.d_max * 1.001).all()

        n_sh = cfg.history.num_coefficients
        occupancy = OccupancyNet(cfg.occupancy).eval()(
            torch.rand(2, 64, 3), torch.rand(2, 500, 3), torch.tensor([500, 20]),
            torch.randn(2, 64, n_sh))
        assert occupancy.shape == (2, 64) and occupancy.dtype == torch.float32
        assert ((occupancy >= 0) & (occupancy <= 1)).all()

        samples = 16
        coverage = CoverageNet(cfg.coverage).eval()(
            torch.rand(1, 3, samples, 4), torch.randn(1, 3, samples, n_sh), torch.randn(1, 3, 3))
        assert coverage.visibility.shape == (1, 3, samples)
        assert coverage.coefficients.shape == (1, 3, samples, n_sh)


def test_from_cfg_reads_the_models_section_of_a_composed_config():
    from omegaconf import OmegaConf

    from macarons_launch.config import plain_config

    document = OmegaConf.load(PRESETS / "cpu.yaml")
    cfg = ModelsConfig.from_cfg(plain_config(document))
    assert cfg.depth.num_planes == document.models.depth.num_planes
    assert cfg.depth.decoder_channels == tuple(document.models.depth.decoder_channels)
    assert cfg.history.num_coefficients == 64
