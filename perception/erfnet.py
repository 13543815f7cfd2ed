"""ERFNet (Romera et al., T-ITS 2017) as published, for soil / crop / weed segmentation.

The layer sequence, channel widths, dilations, dropout rates (0.03 in the 64-channel stage,
0.3 in the 128-channel stage, none in the decoder) and BatchNorm eps (1e-3) follow the
authors' reference implementation.  With 3 output classes the net has about 2.06 M parameters.

The encoder downsamples by 8, so `ERFNet.forward` accepts any input size: it pads the input
(reflect) to a multiple of 8 and crops the logits back to the input size.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

NUM_CLASSES = 3
SIZE_MULTIPLE = 8


class DownsamplerBlock(nn.Module):
    """Strided 3x3 conv concatenated with a 2x2 max-pool, then BN + ReLU (halves H and W)."""

    def __init__(self, ninput: int, noutput: int) -> None:
        super().__init__()
        if noutput <= ninput:
            raise ValueError(f"DownsamplerBlock needs noutput > ninput, got {ninput} -> {noutput}")
        self.conv = nn.Conv2d(ninput, noutput - ninput, (3, 3), stride=2, padding=1, bias=True)
        self.pool = nn.MaxPool2d(2, stride=2)
        self.bn = nn.BatchNorm2d(noutput, eps=1e-3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(torch.cat([self.conv(x), self.pool(x)], 1)))


class non_bottleneck_1d(nn.Module):  # noqa: N801 - the published name
    """Residual block of factorised (3x1, 1x3) convolutions, the second pair dilated."""

    def __init__(self, chann: int, dropprob: float, dilated: int) -> None:
        super().__init__()
        self.conv3x1_1 = nn.Conv2d(chann, chann, (3, 1), stride=1, padding=(1, 0), bias=True)
        self.conv1x3_1 = nn.Conv2d(chann, chann, (1, 3), stride=1, padding=(0, 1), bias=True)
        self.bn1 = nn.BatchNorm2d(chann, eps=1e-03)
        self.conv3x1_2 = nn.Conv2d(
            chann, chann, (3, 1), stride=1, padding=(dilated, 0), bias=True, dilation=(dilated, 1)
        )
        self.conv1x3_2 = nn.Conv2d(
            chann, chann, (1, 3), stride=1, padding=(0, dilated), bias=True, dilation=(1, dilated)
        )
        self.bn2 = nn.BatchNorm2d(chann, eps=1e-03)
        self.dropout = nn.Dropout2d(dropprob)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.conv3x1_1(x))
        out = F.relu(self.bn1(self.conv1x3_1(out)))
        out = F.relu(self.conv3x1_2(out))
        out = self.bn2(self.conv1x3_2(out))
        if self.dropout.p != 0:
            out = self.dropout(out)
        return F.relu(out + x)


class Encoder(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.initial_block = DownsamplerBlock(3, 16)
        layers: list[nn.Module] = [DownsamplerBlock(16, 64)]
        layers += [non_bottleneck_1d(64, 0.03, 1) for _ in range(5)]
        layers.append(DownsamplerBlock(64, 128))
        for _ in range(2):
            layers += [non_bottleneck_1d(128, 0.3, d) for d in (2, 4, 8, 16)]
        self.layers = nn.ModuleList(layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.initial_block(x)
        for layer in self.layers:
            out = layer(out)
        return out


class UpsamplerBlock(nn.Module):
    """3x3 transposed conv, stride 2 (doubles H and W), then BN + ReLU."""

    def __init__(self, ninput: int, noutput: int) -> None:
        super().__init__()
        self.conv = nn.ConvTranspose2d(ninput, noutput, 3, stride=2, padding=1, output_padding=1, bias=True)
        self.bn = nn.BatchNorm2d(noutput, eps=1e-3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)))


class Decoder(nn.Module):
    def __init__(self, num_classes: int) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            [
                UpsamplerBlock(128, 64),
                non_bottleneck_1d(64, 0, 1),
                non_bottleneck_1d(64, 0, 1),
                UpsamplerBlock(64, 16),
                non_bottleneck_1d(16, 0, 1),
                non_bottleneck_1d(16, 0, 1),
            ]
        )
        self.output_conv = nn.ConvTranspose2d(16, num_classes, 2, stride=2, padding=0, output_padding=0, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = x
        for layer in self.layers:
            out = layer(out)
        return self.output_conv(out)


def pad_amounts(height: int, width: int, multiple: int = SIZE_MULTIPLE) -> tuple[int, int]:
    """Bottom and right padding that bring (height, width) up to a multiple of `multiple`."""
    if height < 1 or width < 1:
        raise ValueError(f"image size must be positive, got {height} x {width}")
    return (-height) % multiple, (-width) % multiple


class ERFNet(nn.Module):
    """ERFNet: N x 3 x H x W float input (normalised) -> N x num_classes x H x W logits."""

    def __init__(self, num_classes: int = NUM_CLASSES) -> None:
        super().__init__()
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        self.num_classes = num_classes
        self.encoder = Encoder()
        self.decoder = Decoder(num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"ERFNet expects N x 3 x H x W input, got shape {tuple(x.shape)}")
        h, w = int(x.shape[2]), int(x.shape[3])
        pad_h, pad_w = pad_amounts(h, w)
        if pad_h or pad_w:
            # reflect needs pad < size; replicate works for tiny inputs too.
            mode = "reflect" if (pad_h < h and pad_w < w) else "replicate"
            x = F.pad(x, (0, pad_w, 0, pad_h), mode=mode)
        out = self.decoder(self.encoder(x))
        return out[:, :, :h, :w]


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
