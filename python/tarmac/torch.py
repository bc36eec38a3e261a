"""``tarmac.torch``: Tarmac's driving cost as a PyTorch autograd function, so a policy or a world
model in PyTorch trains through it (thesis eq. 5.15 / 5.16) without reimplementing it.

``DrivingCost.apply(actions, bev, state, target, options)`` (or :func:`driving_cost`) is
``tarmac.cost``: the forward pass evaluates it on Rust threads in ``float64``, the backward pass
returns its analytic gradient with respect to ``actions`` (the only input the cost is
differentiated in; the BEV, the start state and the target are constants). Gradients flow back
into whatever produced ``actions``.

Requires the ``torch`` extra (``pip install ./python[torch]``). Tensors may live on any device;
they are moved to the CPU for the cost and the results come back on the device and in the dtype
of ``actions``.
"""

from __future__ import annotations

import numpy as np
import torch

from tarmac.costs import cost as _cost


def _numpy(t, dtype) -> np.ndarray:
    if isinstance(t, torch.Tensor):
        t = t.detach().cpu().numpy()
    return np.ascontiguousarray(np.asarray(t), dtype=dtype)


class DrivingCost(torch.autograd.Function):
    """The cost of ``actions`` (``[T, 2]`` or ``[B, T, 2]``) from ``state`` against ``bev`` and
    ``target`` (shapes of ``tarmac.cost``), with ``tarmac.cost``'s keyword arguments in
    ``options``; returns the cost, ``[]`` or ``[B]``."""

    @staticmethod
    def forward(ctx, actions, bev, state, target, options=None):
        if not isinstance(actions, torch.Tensor) or not actions.is_floating_point():
            raise TypeError("actions must be a floating-point torch.Tensor")
        bev_np = np.ascontiguousarray(
            bev.detach().cpu().numpy() if isinstance(bev, torch.Tensor) else np.asarray(bev)
        )
        if bev_np.dtype != np.bool_:
            bev_np = bev_np.astype(np.uint8, copy=False)
        out = _cost(bev_np, _numpy(state, np.float64), _numpy(actions, np.float64),
                    _numpy(target, np.float64), **(options or {}))
        ctx.save_for_backward(torch.from_numpy(out["grad"]).to(actions.device, actions.dtype))
        return torch.from_numpy(np.asarray(out["cost"])).to(actions.device, actions.dtype)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_cost):
        (grad,) = ctx.saved_tensors
        return grad_cost[..., None, None] * grad, None, None, None, None


def driving_cost(actions: torch.Tensor, bev, state, target, **options) -> torch.Tensor:
    """``DrivingCost.apply(actions, bev, state, target, options)``."""
    return DrivingCost.apply(actions, bev, state, target, options)
