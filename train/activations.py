"""Hidden activations of the policies beyond torch's own (``activation`` in a training config)."""

from __future__ import annotations

import torch
from torch import nn

_ONE = torch.ones(())  # a float32 0-d tensor: a Python float operand is converted to a tensor at every call


def _sigmoid_tanh(x):
    """2 sigmoid(2x) - 1, the doublings as additions (exact, as the products by 2.0 were) and the
    1 a tensor: the floats of ``torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)`` bit for bit, without its
    three scalar-to-tensor copies (24 -> 16 us at the rollout's 128 x 64)."""
    s = torch.sigmoid(x + x)
    return s.add_(s).sub_(_ONE)


class _SigmoidTanh(torch.autograd.Function):
    """tanh(x) as 2 sigmoid(2x) - 1, with tanh's own backward (1 - y^2) on the saved output."""

    @staticmethod
    def forward(ctx, x):
        y = _sigmoid_tanh(x)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad):
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


class FastTanh(nn.Module):
    """tanh computed as 2 sigmoid(2x) - 1 (``activation = "fast_tanh"``): within 2e-7 of ``torch.tanh``
    in float32, and about 3x cheaper on CPUs, where torch's float tanh kernel costs ~7x its sigmoid
    (2048 x 64 floats, one thread: tanh 0.53 ms, sigmoid 0.08 ms); the tanh of a 64 x 64 PPO
    network's gradient step is then ~10 % of it instead of ~25 %. (Not tanh's floats bit for bit:
    a model keeps the activation it was trained with.)"""

    def forward(self, x):
        if x.requires_grad and torch.is_grad_enabled():
            return _SigmoidTanh.apply(x)
        # no graph to record (PPO's rollout pass, predict): the Function's forward without its
        # Python machinery (~10 us a call), the same ops and floats
        return _sigmoid_tanh(x)
