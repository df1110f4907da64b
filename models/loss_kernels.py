"""How the depth loss's inner kernels run, and a switch back to how they ran before.

box_mean3 is SSIM's 3 x 3 box mean (stride 1, no padding), torch's ``avg_pool2d(x, 3, 1)``
computed on CPU as nine shifted sums. On CPU torch's kernel is slow at the loss's shapes (one
thread, a (9, 3, 92, 162) input: forward 6.6 ms and forward + backward 26-52 ms, against 0.6 ms
and 6.5 ms for the sums) and it was half of a depth update's time. The nine slices are added in
the kernel's own order (window rows top to bottom, each left to right) and the sum divided by 9,
which is what its CPU kernel does, so the values are the same bit for bit; the backward
collects, for each input pixel, the gradient / 9 of its nine windows in the order the kernel's
backward adds them, also bit for bit (tests/models/test_loss_kernels.py). On other devices
torch's kernel is used: it is fast there.

reference(): within it, box_mean3 calls avg_pool2d everywhere, models.depth_loss computes as it
did before it was made cheaper (SSIM's target statistics again for every image pair, on the
target copied per source; SSIM and the photometric error out of place where no gradient is
needed; the in-image test of every warp, which border padding never uses) and the depth
network's cost volume takes its L1 through autograd's own backward. The same values bit for
bit, at the old cost: benchmarks/bench_depth_update.py times the old path under it.
"""

from __future__ import annotations

import contextlib
import contextvars

import torch
from torch.autograd.function import once_differentiable
from torch.nn import functional as F

_REFERENCE = contextvars.ContextVar("depth_loss_reference_kernels", default=False)


@contextlib.contextmanager
def reference():
    """Within: the depth loss's kernels as before (see the module's docstring)."""
    token = _REFERENCE.set(True)
    try:
        yield
    finally:
        _REFERENCE.reset(token)


def in_reference() -> bool:
    return _REFERENCE.get()


def _nine_sums(x: torch.Tensor, height: int, width: int) -> torch.Tensor:
    total = x[..., 0:height, 0:width] + x[..., 0:height, 1:width + 1]
    for i in range(3):
        for j in range(3):
            if i or j > 1:
                total += x[..., i:i + height, j:j + width]
    return total


class _BoxMean3(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        return _nine_sums(x, x.shape[-2] - 2, x.shape[-1] - 2).div_(9)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        height, width = grad.shape[-2:]
        return _nine_sums(F.pad(grad / 9, (2, 2, 2, 2)), height + 2, width + 2)


def box_mean3(x: torch.Tensor) -> torch.Tensor:
    """(..., H - 2, W - 2) means of the 3 x 3 windows of x (..., H, W), H, W >= 3."""
    if x.shape[-1] < 3 or x.shape[-2] < 3:
        raise ValueError(f"box_mean3 needs at least 3 x 3 pixels, got {tuple(x.shape)}")
    if x.device.type != "cpu" or in_reference():
        pooled = F.avg_pool2d(x.reshape(-1, 1, *x.shape[-2:]), 3, 1)
        return pooled.reshape(*x.shape[:-2], *pooled.shape[-2:])
    return _BoxMean3.apply(x)
