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
        flat = x.reshape(-1, tokens, width)
        qkv = self.qkv(flat).view(flat.shape[0], tokens, 3, self.heads, head_width)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)            # (N, heads, T, hw)
        if key_mask is not None:
            key_mask = key_mask.reshape(-1, tokens)
        if key_mask is None or bool(key_mask.all()):
            attended = nn.functional.scaled_dot_product_attention(q, k, v)
        else:
            # A set without any real key would give NaN; it attends to all its
            # (padding) keys instead and its update is then zeroed.
            empty = ~key_mask.any(dim=-1, keepdim=True)
            mask = (key_mask | empty)[..., None, None, :]
            attended = nn.functional.scaled_dot_product_attention(q, k, v, attn_mask=mask)
            attended = attended.masked_fill(empty[..., None, None], 0.0)
        attended = attended.transpose(1, 2).reshape(*lead, tokens, width)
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
