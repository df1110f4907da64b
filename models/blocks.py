"""Building blocks shared by the point networks, and the initialisation rule.

Initialisation (paper appendix): Kaiming for linear and convolution layers,
Xavier for the projections inside self-attention.
"""

from __future__ import annotations

import torch
from torch import nn


class SelfAttention(nn.Module):
    """Multi-head self-attention with a key mask that tolerates empty sets.

    x: (..., T, width); key_mask: (..., T) bool, True for real tokens (None:
    all real). Returns (..., T, width). A token whose every key is masked
    attends to nothing and gets a zero update, instead of NaN.
    """

    def __init__(self, width: int, heads: int):
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} not divisible by heads {heads}")
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)
        self.qkv.is_attention = True
        self.out.is_attention = True

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        *lead, tokens, width = x.shape
        head_width = width // self.heads
        qkv = self.qkv(x).reshape(*lead, tokens, 3, self.heads, head_width)
        q, k, v = qkv.movedim(-3, 0).movedim(-2, -3).unbind(0)   # (..., heads, T, hw)
        mask = None
        if key_mask is not None:
            mask = key_mask[..., None, None, :]
        if mask is None:
            attended = nn.functional.scaled_dot_product_attention(q, k, v)
        else:
            scores = (q @ k.transpose(-1, -2)) * head_width ** -0.5
            # A finite fill keeps fully masked rows finite; multiplying by the
            # mask then zeroes them (and leaves other rows unchanged).
            scores = scores.masked_fill(~mask, torch.finfo(scores.dtype).min)
            weights = torch.softmax(scores, dim=-1) * mask
            attended = weights @ v
        attended = attended.movedim(-3, -2).reshape(*lead, tokens, width)
        return self.out(attended)


class TransformerLayer(nn.Module):
    """Pre-norm self-attention + feed-forward block, residual on both."""

    def __init__(self, width: int, heads: int, ffn_width: int):
        super().__init__()
        self.norm_attention = nn.LayerNorm(width)
        self.attention = SelfAttention(width, heads)
        self.norm_ffn = nn.LayerNorm(width)
        self.ffn = nn.Sequential(nn.Linear(width, ffn_width), nn.ReLU(inplace=True),
                                 nn.Linear(ffn_width, width))

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.attention(self.norm_attention(x), key_mask)
        return x + self.ffn(self.norm_ffn(x))


def initialise(module: nn.Module) -> None:
    """Kaiming (fan-in, ReLU) for conv/linear layers, Xavier for attention; zero biases."""
    for sub in module.modules():
        if isinstance(sub, nn.Linear) and getattr(sub, "is_attention", False):
            nn.init.xavier_uniform_(sub.weight)
            nn.init.zeros_(sub.bias)
        elif isinstance(sub, (nn.Linear, nn.Conv2d)):
            nn.init.kaiming_normal_(sub.weight, mode="fan_in", nonlinearity="relu")
            if sub.bias is not None:
                nn.init.zeros_(sub.bias)
        elif isinstance(sub, (nn.BatchNorm2d, nn.LayerNorm)):
            nn.init.ones_(sub.weight)
            nn.init.zeros_(sub.bias)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
