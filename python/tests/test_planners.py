"""The planners from Python: each lowers the cost below the do-nothing plan, reports the cost
and trajectory ``tarmac.cost`` gives its actions, is deterministic, warm-starts until reset, and
rejects bad settings and inputs."""

import numpy as np
import pytest

import tarmac

CHANNELS = 12


def road_scene(h=96, w=96, obstacle=False):
    """A straight road ahead (channel 0 road, 1 route) and optionally a vehicle (channel 6) on it."""
    bev = np.zeros((CHANNELS, h, w), np.uint8)
    bev[0, :, w // 2 - 12: w // 2 + 12] = 1
    bev[1, :, w // 2 - 6: w // 2 + 6] = 1
    if obstacle:
        bev[6, h - 40: h - 30, w // 2 - 5: w // 2 + 5] = 1
    return bev


@pytest.mark.parametrize("planner", [
    tarmac.GradientMPC(), tarmac.GradCem(), tarmac.Mppi(samples=64)])
def test_each_planner_beats_doing_nothing_and_reports_its_plan(planner):
    bev, state, target = road_scene(), np.array([0.0, 0.0, 0.0, 4.0]), np.array([6.0, 1.5, 0.0])
    plan = planner.plan(bev, state, target, meters_per_pixel=0.2)
    t = plan["actions"].shape[0]
    assert plan["actions"].shape == (10, 2) and plan["trajectory"].shape == (10, 4)
    assert np.all(np.abs(plan["actions"]) <= 1)
    np.testing.assert_array_equal(plan["first_action"], plan["actions"][0])
    idle = tarmac.cost(bev, state, np.zeros((t, 2)), target, meters_per_pixel=0.2)["cost"]
    exact = tarmac.cost(bev, state, plan["actions"], target, meters_per_pixel=0.2)
    assert exact["cost"] < idle
    assert plan["cost"] == pytest.approx(exact["cost"], rel=1e-3)
    np.testing.assert_allclose(plan["trajectory"], exact["trajectory"], rtol=1e-4, atol=1e-4)
    assert plan["breakdown"]["total"] == pytest.approx(plan["cost"], rel=1e-6)
    assert len(plan["breakdown"]["per_class"]) == CHANNELS


def test_plans_are_deterministic_and_warm_start_until_reset():
    bev, state, target = road_scene(obstacle=True), np.array([0.0, 0.0, 0.0, 6.0]), np.array([8.0, 0.0])
    a, b = tarmac.GradCem(seed=3), tarmac.GradCem(seed=3)
    first = a.plan(bev, state, target)
    np.testing.assert_array_equal(first["actions"], b.plan(bev, state, target)["actions"])
    mpc = tarmac.GradientMPC(iterations=5)
    cold = mpc.plan(bev, state, target)["actions"]
    warm = mpc.plan(bev, state, target)["actions"]
    assert not np.array_equal(cold, warm), "the second call starts from the first plan"
    mpc.reset()
    np.testing.assert_array_equal(mpc.plan(bev, state, target)["actions"], cold)


def test_the_planner_brakes_for_a_vehicle_ahead():
    state, target = np.array([0.0, 0.0, 0.0, 8.0]), np.array([12.0, 0.0, 0.0])
    free = tarmac.GradientMPC().plan(road_scene(), state, target)
    blocked = tarmac.GradientMPC().plan(road_scene(obstacle=True), state, target)
    assert blocked["trajectory"][-1, 3] < free["trajectory"][-1, 3]


def test_bad_settings_and_inputs_raise():
    with pytest.raises(ValueError, match="unknown field"):
        tarmac.GradientMPC(iteratons=3)
    with pytest.raises(ValueError, match="horizon = 0"):
        tarmac.Mppi(horizon=0)
    planner = tarmac.GradientMPC()
    with pytest.raises(ValueError, match="12"):
        planner.plan(np.zeros((3, 8, 8), np.uint8), np.zeros(4), np.ones(2))
    with pytest.raises(ValueError, match="0 or 1"):
        planner.plan(np.full((12, 8, 8), 2, np.uint8), np.zeros(4), np.ones(2))
    with pytest.raises(ValueError, match="state"):
        planner.plan(np.zeros((12, 8, 8), np.uint8), np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match="prior"):
        planner.plan(np.zeros((12, 8, 8), np.uint8), np.zeros(4), np.ones(2), prior=np.zeros((4, 2)))
