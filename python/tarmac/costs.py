"""``tarmac.cost``: the driving cost (thesis §3.3) and its analytic gradient with respect to the
actions, from NumPy, batched over a leading dimension and evaluated on Rust threads.

Each batch element is exactly a ``tarmac cost eval`` request: the ``f64`` engine, the same
defaults, and the same parameter names (``weights``, ``target_weights``, ``action_weights``,
``ego_model``, ``cost``), so the two agree to the bit.
"""

from __future__ import annotations

import numpy as np

from tarmac import _native


def _float_array(name: str, value, ndims: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be a real array, got dtype {a.dtype}")
    if a.ndim not in ndims:
        raise ValueError(f"{name} must have {' or '.join(map(str, ndims))} dimensions, got shape {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float64)


def cost(bev, state, actions, target, *, meters_per_pixel: float = 0.2, weights=None,
         target_weights: dict | None = None, action_weights: dict | None = None,
         ego_model: dict | None = None, cost: dict | None = None,
         breakdown: bool = True, precision: str = "f64") -> dict:
    """The cost of ``actions`` from ``state`` against ``bev`` and ``target``.

    Shapes, unbatched or with a leading batch dimension ``B``: ``bev`` ``uint8 [C, H, W]`` (0/1,
    the SPEC §1 layout), ``state`` ``[4]`` (``x, y, yaw, v`` in the BEV's ego frame), ``actions``
    ``[T, 2]`` (acc, steer), ``target`` ``[2]`` or ``[3]`` (a NaN heading drops the heading
    term). ``weights`` are the class weights, one per channel (default: the thesis MPC's).

    Returns a dict of arrays (with the batch dimension if the inputs had one): ``cost``,
    ``grad`` (``[T, 2]``, the analytic gradient), ``trajectory`` (``[T, 4]``, the predicted
    states) and, with ``breakdown`` (the default; one more pass per class, so training loops
    turn it off), ``per_class`` (``[C]``), ``map``, ``target`` and ``jerk``. ``precision``
    ``"f64"`` is the exact engine of ``tarmac cost eval``; ``"f32"`` the planners' fast engine
    (heatmap powers to about 3e-7 relative; no breakdown).
    """
    bev = np.asarray(bev)
    if bev.dtype not in (np.uint8, np.bool_):
        raise TypeError(f"bev must be uint8 (0/1) or bool, got dtype {bev.dtype}")
    if bev.ndim not in (3, 4):
        raise ValueError(f"bev must be [C, H, W] or [B, C, H, W], got shape {bev.shape}")
    batched = bev.ndim == 4
    state = _float_array("state", state, (2,) if batched else (1,))
    actions = _float_array("actions", actions, (3,) if batched else (2,))
    target = _float_array("target", target, (2,) if batched else (1,))
    bev = np.ascontiguousarray(bev, dtype=np.uint8)
    if not batched:
        bev, state, actions, target = bev[None], state[None], actions[None], target[None]
    if weights is not None:
        weights = [float(w) for w in np.asarray(weights, dtype=np.float64).ravel()]
    out = _native.cost(bev, state, actions, target, meters_per_pixel=float(meters_per_pixel),
                       weights=weights, target_weights=target_weights,
                       action_weights=action_weights, ego_model=ego_model, cost=cost,
                       breakdown=bool(breakdown), precision=precision)
    if not batched:
        out = {k: v[0] for k, v in out.items()}
    return out
