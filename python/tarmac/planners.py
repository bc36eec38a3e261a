"""The planners over the differentiable cost from Python: ``GradientMPC`` (thesis Algorithm 1),
``GradCem`` and ``Mppi``, with the kinematic bicycle as ego model.

``planner.plan(bev, state, target)`` plans one control step on a BEV (``uint8 [C, H, W]``, 0/1,
the SPEC §1 layout, e.g. a ``DriveEnv`` observation's ``bev``), a start state (``[4]``,
``x, y, yaw, v`` in the BEV's ego frame: ``(0, 0, 0, v)`` for the ego itself) and a target
(``[2]`` or ``[3]``, e.g. the observation's ``target[:3]``). It returns the optimised
``actions [T, 2]``, the ``first_action`` to execute, the predicted ``trajectory [T, 4]``, the
``cost`` (in the planner's ``float32`` engine) and its ``breakdown`` by class, step and term.
A planner warm-starts from its previous plan; ``reset()`` forgets it.

Settings are the Rust configs' fields as keyword arguments (``horizon``, ``iterations``,
``lr``, ...; defaults the thesis's); the cost's parameters are ``tarmac.cost``'s.
"""

from __future__ import annotations

import numpy as np

from tarmac import _native


class _Planner:
    kind = ""

    def __init__(self, *, weights=None, target_weights: dict | None = None,
                 action_weights: dict | None = None, ego_model: dict | None = None,
                 cost: dict | None = None, **settings):
        if weights is not None:
            weights = [float(w) for w in np.asarray(weights, dtype=np.float64).ravel()]
        self.native = _native.Planner(self.kind, settings or None, weights=weights,
                                      target_weights=target_weights,
                                      action_weights=action_weights, ego_model=ego_model,
                                      cost=cost)

    def plan(self, bev, state, target, *, meters_per_pixel: float = 0.2, prior=None) -> dict:
        """One control step's plan (module docs); ``prior`` (``[T, 2]``) is one more start."""
        bev = np.asarray(bev)
        if bev.dtype not in (np.uint8, np.bool_):
            raise TypeError(f"bev must be uint8 (0/1) or bool, got dtype {bev.dtype}")
        if bev.ndim != 3:
            raise ValueError(f"bev must be [C, H, W], got shape {bev.shape}")
        as_f64 = lambda a: np.ascontiguousarray(np.asarray(a, dtype=np.float64))  # noqa: E731
        return self.native.plan(np.ascontiguousarray(bev, dtype=np.uint8), as_f64(state),
                                as_f64(target), meters_per_pixel=float(meters_per_pixel),
                                prior=None if prior is None else as_f64(prior))

    def reset(self) -> None:
        """Forgets the warm start (at the start of an episode)."""
        self.native.reset()


class GradientMPC(_Planner):
    """Gradient MPC: Adam on the whole action sequence through the ego model and the cost."""

    kind = "mpc"


class GradCem(_Planner):
    """GradCEM: CEM whose samples are refined by a few gradient steps."""

    kind = "gradcem"


class Mppi(_Planner):
    """MPPI: exponentially weighted noisy samples around the mean (the cost only, no gradient)."""

    kind = "mppi"
