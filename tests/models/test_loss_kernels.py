import pytest
import torch
from torch.nn import functional as F

from models.loss_kernels import box_mean3, reference
from models.depth_loss import ssim


@pytest.mark.parametrize("shape", [(2, 3, 9, 14), (2, 3, 2, 7, 5), (4, 3, 3), (3, 3)])
def test_the_box_mean_is_torchs_avg_pool_bit_for_bit_forward_and_backward(shape):
    generator = torch.Generator().manual_seed(len(shape))
    x = torch.rand(shape, generator=generator, requires_grad=True)
    grad = torch.randn(*shape[:-2], shape[-2] - 2, shape[-1] - 2, generator=generator)
    flat = x.reshape(-1, 1, *shape[-2:])
    expected = F.avg_pool2d(flat, 3, 1).reshape(grad.shape)
    (expected_grad,) = torch.autograd.grad(expected, x, grad)
    got = box_mean3(x)
    (got_grad,) = torch.autograd.grad(got, x, grad)
    assert torch.equal(got, expected) and torch.equal(got_grad, expected_grad)
    with reference():
        assert torch.equal(box_mean3(x), expected)
    # And what it is: each output the mean of its 3 x 3 window, summed apart in float64.
    windows = x.detach().double().unfold(-2, 3, 1).unfold(-2, 3, 1)
    torch.testing.assert_close(got.double(), windows.mean(dim=(-1, -2)), rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="3 x 3"):
        box_mean3(torch.zeros(4, 2, 5))


def test_ssim_of_broadcast_targets_is_that_of_expanded_copies():
    generator = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 3, 10, 12, generator=generator)
    y = torch.rand(2, 1, 3, 10, 12, generator=generator)
    expanded = ssim(x.flatten(0, 1), y.expand_as(x).flatten(0, 1)).unflatten(0, (2, 3))
    assert torch.equal(ssim(x, y), expanded)
    assert float(ssim(y, y).min()) > 0.999
