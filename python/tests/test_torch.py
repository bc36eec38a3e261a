"""``tarmac.torch.DrivingCost`` against a pure-PyTorch reference of the cost written here from
SPEC §4 (thesis eq. 5.1–5.10): the same value, the same gradient (the kernel's analytic one
against torch's autograd of the reference), finite differences (``gradcheck``), and a policy
trained through it lowering the cost."""

import math

import numpy as np
import pytest
import torch

import tarmac
from tarmac.torch import DrivingCost, driving_cost

DEFAULTS = tarmac._native.cost_defaults()


def reference_cost(bev, state, actions, target, res, weights=None, p=DEFAULTS):
    """The cost of SPEC §4 the slow, obvious way in float64 torch: the kinematic bicycle, the
    heatmap ``(L·G)^α`` over every pixel, the discounted location and heading pull, the jerk."""
    c, h, w = bev.shape
    hp, ego, tw, aw = p["cost"], p["ego_model"], p["target_weights"], p["action_weights"]
    class_w = torch.tensor(weights if weights is not None else p["weights"], dtype=torch.float64)
    masks = torch.as_tensor(bev != 0, dtype=torch.float64).reshape(c, h * w)
    rows = torch.arange(h, dtype=torch.float64).repeat_interleave(w)
    cols = torch.arange(w, dtype=torch.float64).repeat(h)
    fwd, left = (h - 0.5 - rows) * res, (w / 2 - 0.5 - cols) * res
    x, y, yaw, v = (torch.tensor(float(s), dtype=torch.float64) for s in state)
    total = torch.zeros((), dtype=torch.float64)
    disc, prev = 1.0, None
    for t in range(actions.shape[0]):
        acc, steer = actions[t, 0], actions[t, 1]
        tan_d = torch.tan(steer * ego["steer_gain"])
        beta = torch.atan(tan_d * ego["l_r"] / ego["wheelbase"])
        vdt = v * ego["dt"]
        x, y = x + vdt * torch.cos(yaw + beta), y + vdt * torch.sin(yaw + beta)
        yaw = yaw + vdt * torch.cos(beta) * tan_d / ego["wheelbase"]
        v = torch.relu(v + acc * ego["accel_gain"] * ego["dt"])
        dx, dy = fwd - x, left - y
        a_long = torch.cos(yaw) * dx + torch.sin(yaw) * dy
        a_lat = torch.cos(yaw) * dy - torch.sin(yaw) * dx
        d_lat = v * hp["k_lat_v"] + hp["k_lat"] * hp["width"] + hp["b_lat"] + hp["b_lat_v"]
        d_long = v * hp["k_long_v"] + hp["k_long"] * hp["length"] + hp["b_long"] + hp["b_long_v"]
        lat = torch.relu((d_lat - a_lat.abs()) / (d_lat - hp["width"] / 2))
        lon = torch.clamp((d_long - a_long.abs()) / (d_long - hp["length"] / 2), 0.0, 1.0)
        heat = (lat * lon) ** hp["alpha"]
        step = (masks @ heat * class_w).sum()
        step = step + tw["location"] * ((x - target[0]).abs() + (y - target[1]).abs())
        if len(target) > 2 and not math.isnan(target[2]):
            e = yaw - target[2]
            step = step + tw["yaw"] * torch.atan2(torch.sin(e), torch.cos(e)).abs()
        total = total + disc * step
        if prev is not None:
            total = total + aw["acc_jerk"] * (acc - prev[0]) ** 2
            total = total + aw["steer_jerk"] * (steer - prev[1]) ** 2
        prev = (acc, steer)
        disc *= hp["discount"]
    return total


def random_case(rng, h=40, w=32):
    bev = (rng.random((12, h, w)) < 0.3).astype(np.uint8)
    state = np.array([rng.uniform(0, 2), rng.uniform(-1, 1), rng.uniform(-0.3, 0.3),
                      rng.uniform(0.5, 8)])
    actions = np.stack([rng.uniform(-0.8, 0.8, 8), rng.uniform(-0.5, 0.5, 8)], axis=1)
    target = np.array([rng.uniform(5, 20), rng.uniform(-3, 3), rng.uniform(-0.5, 0.5)])
    return bev, state, actions, target


def test_value_and_gradient_equal_the_pytorch_reference():
    rng = np.random.default_rng(5)
    for case in range(4):
        bev, state, actions, target = random_case(rng)
        if case == 3:
            target[2] = np.nan  # no heading term
        a = torch.tensor(actions, requires_grad=True)
        ref = reference_cost(bev, state, a, target, res=0.5)
        ref.backward()
        a2 = torch.tensor(actions, requires_grad=True)
        got = driving_cost(a2, bev, state, target, meters_per_pixel=0.5, precision="f64")
        got.backward()
        assert got.item() == pytest.approx(ref.item(), rel=1e-9), case
        torch.testing.assert_close(a2.grad, a.grad, rtol=1e-7, atol=1e-7 * a.grad.abs().max().item())
        # The default, the planners' float32 engine, to its documented accuracy.
        a3 = torch.tensor(actions, requires_grad=True)
        fast = driving_cost(a3, bev, state, target, meters_per_pixel=0.5)
        fast.backward()
        assert fast.item() == pytest.approx(ref.item(), rel=1e-5), case
        torch.testing.assert_close(a3.grad, a.grad, rtol=1e-3, atol=1e-3 * a.grad.abs().max().item())


def test_gradient_equals_finite_differences():
    rng = np.random.default_rng(8)
    bev, state, actions, target = random_case(rng, 24, 24)
    a = torch.tensor(actions, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda a: DrivingCost.apply(a, bev, state, target,
                                    {"meters_per_pixel": 0.5, "precision": "f64"}),
        (a,), eps=1e-6, atol=1e-4, rtol=1e-4)


def test_batched_cost_on_tensors_and_float32_policy_outputs():
    rng = np.random.default_rng(2)
    cases = [random_case(rng) for _ in range(3)]
    bev = torch.tensor(np.stack([c[0] for c in cases]))
    state = torch.tensor(np.stack([c[1] for c in cases]))
    actions = torch.tensor(np.stack([c[2] for c in cases]), dtype=torch.float32, requires_grad=True)
    target = torch.tensor(np.stack([c[3] for c in cases]))
    cost = driving_cost(actions, bev, state, target, meters_per_pixel=0.5, precision="f64")
    assert cost.shape == (3,) and cost.dtype == torch.float32
    cost.sum().backward()
    single = tarmac.cost(cases[1][0], cases[1][1], actions.detach()[1].double().numpy(),
                         cases[1][3], meters_per_pixel=0.5)
    assert cost[1].item() == pytest.approx(single["cost"], rel=1e-6)
    np.testing.assert_allclose(actions.grad[1].numpy(), single["grad"], rtol=1e-5, atol=1e-3)


def test_a_policy_trained_through_the_cost_lowers_it():
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    bev, state, _, target = random_case(rng, 32, 32)
    policy = torch.nn.Sequential(torch.nn.Linear(4, 32), torch.nn.Tanh(), torch.nn.Linear(32, 16),
                                 torch.nn.Tanh())
    opt = torch.optim.Adam(policy.parameters(), lr=3e-2)
    x = torch.tensor(state, dtype=torch.float32)
    costs = []
    for _ in range(60):
        actions = policy(x).reshape(8, 2)
        c = driving_cost(actions, bev, state, target, meters_per_pixel=0.5)
        opt.zero_grad()
        c.backward()
        opt.step()
        costs.append(c.item())
    random_actions = np.stack([rng.uniform(-1, 1, (8, 2)) for _ in range(200)])
    n = len(random_actions)
    random_best = tarmac.cost(np.repeat(bev[None], n, 0), np.repeat(state[None], n, 0),
                              random_actions, np.repeat(target[None], n, 0),
                              meters_per_pixel=0.5)["cost"].min()
    assert costs[-1] < costs[0] and costs[-1] < random_best, (costs[0], costs[-1], random_best)


def test_bad_inputs_raise():
    rng = np.random.default_rng(0)
    bev, state, actions, target = random_case(rng, 8, 8)
    with pytest.raises(TypeError, match="floating-point"):
        DrivingCost.apply(torch.tensor([[1, 2]]), bev, state, target, {})
    with pytest.raises(ValueError, match="0 or 1"):
        driving_cost(torch.tensor(actions), bev * 3, state, target)
