"""ResNet18-style encoder and U-Net decoder of the depth network (written here:
no torchvision, no downloaded weights).

Layer widths follow ResNet18 with a configurable base width ``w``: stem
(7x7 conv, stride 2) -> ``w`` at 1/2, layer1 -> ``w`` at 1/4, layer2 -> ``2w``
at 1/8, layer3 -> ``4w`` at 1/16, layer4 -> ``8w`` at 1/32. The decoder is the
Monodepth2 decoder, resizing to each skip's exact size so any image size works.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with batch norm and an identity (or 1x1) shortcut."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.shortcut = None
        if stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride, bias=False),
                nn.BatchNorm2d(out_channels))

    def forward(self, x):
        out = F.relu(self.bn1(self.conv1(x)), inplace=True)
        out = self.bn2(self.conv2(out))
        identity = x if self.shortcut is None else self.shortcut(x)
        return F.relu(out + identity, inplace=True)


def res_layer(in_channels: int, out_channels: int, stride: int) -> nn.Sequential:
    """Two basic blocks, as in every ResNet18 stage."""
    return nn.Sequential(BasicBlock(in_channels, out_channels, stride),
                         BasicBlock(out_channels, out_channels, 1))


class MatchingEncoder(nn.Module):
    """Stem + layer1: features at 1/2 and 1/4 resolution (the cost volume's features)."""

    def __init__(self, width: int):
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(3, width, 7, 2, 3, bias=False),
                                  nn.BatchNorm2d(width), nn.ReLU(inplace=True))
        self.pool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = res_layer(width, width, 1)

    def forward(self, image: torch.Tensor):
        # ImageNet-like normalisation, as Monodepth2 does for its ResNet input.
        x = (image - 0.45) / 0.225
        half = self.stem(x)
        quarter = self.layer1(self.pool(half))
        return half, quarter


class DeepEncoder(nn.Module):
    """Reduces [features, cost volume] at 1/4 and runs layers 2-4."""

    def __init__(self, width: int, num_planes: int):
        super().__init__()
        self.reduce = nn.Sequential(nn.Conv2d(width + num_planes, width, 3, 1, 1),
                                    nn.ReLU(inplace=True))
        self.layer2 = res_layer(width, 2 * width, 2)
        self.layer3 = res_layer(2 * width, 4 * width, 2)
        self.layer4 = res_layer(4 * width, 8 * width, 2)

    def forward(self, quarter: torch.Tensor, cost_volume: torch.Tensor):
        reduced = self.reduce(torch.cat([quarter, cost_volume], dim=1))
        eighth = self.layer2(reduced)
        sixteenth = self.layer3(eighth)
        return reduced, eighth, sixteenth, self.layer4(sixteenth)


class ConvBlock(nn.Module):
    """Reflection-padded 3x3 convolution + ELU (Monodepth2 decoder unit)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3)

    def forward(self, x):
        return F.elu(self.conv(F.pad(x, (1, 1, 1, 1), mode="reflect")), inplace=True)


class DisparityDecoder(nn.Module):
    """U-Net decoder with disparity logits at 4 scales (full, 1/2, 1/4, 1/8); the depth
    network adds its matching prior and applies the sigmoid."""

    def __init__(self, encoder_channels, decoder_channels):
        super().__init__()
        self.decoder_channels = tuple(decoder_channels)
        self.up0 = nn.ModuleList()
        self.up1 = nn.ModuleList()
        for i in range(4, -1, -1):
            in_channels = encoder_channels[-1] if i == 4 else decoder_channels[i + 1]
            self.up0.append(ConvBlock(in_channels, decoder_channels[i]))
            skip = encoder_channels[i - 1] if i > 0 else 0
            self.up1.append(ConvBlock(decoder_channels[i] + skip, decoder_channels[i]))
        self.heads = nn.ModuleList(nn.Conv2d(decoder_channels[s], 1, 3) for s in range(4))

    def forward(self, features, image_size):
        """features: 5 maps from 1/2 to 1/32; returns 4 disparity logits, finest first."""
        x = features[-1]
        disparities = {}
        for step, i in enumerate(range(4, -1, -1)):
            x = self.up0[step](x)
            size = features[i - 1].shape[-2:] if i > 0 else image_size
            x = F.interpolate(x, size=size, mode="nearest")
            if i > 0:
                x = torch.cat([x, features[i - 1]], dim=1)
            x = self.up1[step](x)
            if i < 4:
                disparities[i] = self.heads[i](F.pad(x, (1, 1, 1, 1), mode="reflect"))
        return tuple(disparities[s] for s in range(4))
