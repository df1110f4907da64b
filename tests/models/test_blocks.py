import math

import torch

from models.blocks import SelfAttention, TransformerLayer, initialise
from models.config import CoverageNetConfig
from models.coverage_net import CoverageNet


def test_initialisation_kaiming_for_linear_xavier_for_attention():
    torch.manual_seed(0)
    net = CoverageNet(CoverageNetConfig(width=256, heads=4, layers=1, ffn_width=512))
    ffn = net.layers[0].ffn[0]                      # Linear(256 -> 512)
    assert abs(ffn.weight.std().item() - math.sqrt(2 / 256)) < 0.005
    qkv = net.layers[0].attention.qkv               # Linear(256 -> 768), Xavier uniform
    bound = math.sqrt(6 / (256 + 768))
    assert qkv.weight.abs().max().item() <= bound + 1e-6
    assert abs(qkv.weight.std().item() - bound / math.sqrt(3)) < 0.003
    assert qkv.bias.abs().max() == 0 and ffn.bias.abs().max() == 0


def test_attention_matches_torch_multihead_attention():
    torch.manual_seed(1)
    ours = SelfAttention(16, 4)
    reference = torch.nn.MultiheadAttention(16, 4, batch_first=True)
    with torch.no_grad():
        reference.in_proj_weight.copy_(ours.qkv.weight)
        reference.in_proj_bias.copy_(ours.qkv.bias)
        reference.out_proj.weight.copy_(ours.out.weight)
        reference.out_proj.bias.copy_(ours.out.bias)
    x = torch.randn(3, 7, 16)
    mask = torch.rand(3, 7) < 0.7
    mask[:, 0] = True
    expected, _ = reference(x, x, x, key_padding_mask=~mask, need_weights=False)
    torch.testing.assert_close(ours(x, mask), expected, atol=1e-5, rtol=1e-5)
    expected, _ = reference(x, x, x, need_weights=False)
    torch.testing.assert_close(ours(x), expected, atol=1e-5, rtol=1e-5)


def test_fully_masked_sets_give_zero_updates_and_finite_gradients():
    layer = TransformerLayer(8, 2, 16)
    initialise(layer)
    x = torch.randn(2, 5, 8, requires_grad=True)
    mask = torch.ones(2, 5, dtype=torch.bool)
    mask[1] = False
    out = layer.attention(layer.norm_attention(x), mask)
    # The update of a set without real keys is the output bias alone (zero after init).
    assert out[1].abs().max() == 0
    out.sum().backward()
    assert torch.isfinite(x.grad).all()
