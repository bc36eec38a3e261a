"""``tarmac.torch``: Tarmac's driving cost as a PyTorch autograd function, so a policy or a world
model in PyTorch trains through it (thesis eq. 5.15 / 5.16) without reimplementing it.

``DrivingCost.apply(actions, bev, state, target, options)`` (or :func:`driving_cost`) is
``tarmac.cost``: the forward pass evaluates it on Rust threads, by default in the planners'
``float32`` engine (``options={"precision": "f64"}`` for the exact one of ``tarmac cost eval``,
about five times slower on a 12 × 192 × 192 frame), the backward pass
returns its analytic gradient with respect to ``actions`` (the only input the cost is
differentiated in; the BEV, the start state and the target are constants). Gradients flow back
into whatever produced ``actions``.

``EgoTransitions`` and ``WorldFrames`` are ``torch.utils.data.Dataset``s over the datasets of
``tarmac collect`` (read by ``tarmac.data``).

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
        options = {"breakdown": False, "precision": "f32", **(options or {})}
        out = _cost(bev_np, _numpy(state, np.float64), _numpy(actions, np.float64),
                    _numpy(target, np.float64), **options)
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


class EgoTransitions(torch.utils.data.Dataset):
    """The transitions of one split of an ego dataset (``tarmac collect ego``) for training an
    ego model: item ``i`` is ``(state [4], action [2], next_state [4])``, float32."""

    def __init__(self, path, split: str | None = "train"):
        from tarmac.data import EgoDataset

        states, actions, following = EgoDataset(path).transitions(split)
        self.states = torch.from_numpy(states.astype(np.float32))
        self.actions = torch.from_numpy(actions.astype(np.float32))
        self.next_states = torch.from_numpy(following.astype(np.float32))

    def __len__(self) -> int:
        return len(self.states)

    def __getitem__(self, i):
        return self.states[i], self.actions[i], self.next_states[i]


class WorldFrames(torch.utils.data.Dataset):
    """The frames of one split of a world dataset (``tarmac collect world``), e.g. for behaviour
    cloning: item ``i`` is a dict of ``bev`` (float32 0/1 ``[C, H, W]``, unpacked on access),
    ``ego`` ``[4]``, ``action`` ``[2]`` (the expert's), ``target`` ``[4]`` (zeros when the
    dataset has none) and ``light``, ``turning``."""

    def __init__(self, path, split: str | None = "train"):
        from tarmac.data import WorldDataset

        self.data = WorldDataset(path)
        self.index = [(e, t) for e in self.data.split(split)
                      for t in range(self.data.episodes[e]["shape"][0])]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i):
        e, t = self.index[i]
        ep = self.data.episodes[e]
        target = ep["target"][t] if ep["target"] is not None else np.zeros(4)
        return {
            "bev": torch.from_numpy(self.data.frames(e, t, t + 1)[0].astype(np.float32)),
            "ego": torch.from_numpy(ep["ego"][t].astype(np.float32)),
            "action": torch.from_numpy(ep["actions"][t].astype(np.float32)),
            "target": torch.from_numpy(np.asarray(target, dtype=np.float32)),
            "light": int(ep["light"][t]),
            "turning": int(ep["turning"][t]),
        }
