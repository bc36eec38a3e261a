"""`tarmac.cost` against `tarmac cost eval`, finite differences, batching and bad input."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import tarmac

ROOT = pathlib.Path(__file__).resolve().parents[2]


def scene(seed, c=12, h=48, w=48, t=10):
    rng = np.random.default_rng(seed)
    bev = (rng.random((c, h, w)) < 0.3).astype(np.uint8)
    state = np.array([0.0, 0.0, 0.0, rng.uniform(0, 8)])
    actions = rng.uniform(-0.8, 0.8, (t, 2))
    target = np.array([rng.uniform(4, 9), rng.uniform(-2, 2), rng.uniform(-0.3, 0.3)])
    return bev, state, actions, target


def tarmac_bin():
    binary = os.environ.get("TARMAC_BIN", str(ROOT / "target" / "debug" / "tarmac"))
    if not os.path.exists(binary):
        subprocess.run(["cargo", "build", "-p", "tarmac"], cwd=ROOT, check=True)
    return binary


def test_equals_the_cli_cost_eval_to_the_bit(tmp_path):
    bev, state, actions, target = scene(1)
    params = {"target_weights": {"location": 0.7, "yaw": 0.3},
              "action_weights": {"acc_jerk": 0.2, "steer_jerk": 0.4}}
    weights = np.linspace(-0.1, 1.0, 12)
    request = {"state": state.tolist(), "actions": actions.tolist(), "target": target.tolist(),
               "bev": bev.tolist(), "meters_per_pixel": 0.25, "weights": weights.tolist(),
               **params}
    path = tmp_path / "request.json"
    path.write_text(json.dumps(request))
    cli = json.loads(subprocess.run([tarmac_bin(), "cost", "eval", "--input", str(path), "--json"],
                                    cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    out = tarmac.cost(bev, state, actions, target, meters_per_pixel=0.25, weights=weights,
                      **params)
    assert out["cost"] == cli["cost"]
    assert out["grad"].tolist() == cli["grad"]
    assert out["per_class"].tolist() == cli["per_class"]
    assert [out["map"], out["target"], out["jerk"]] == [cli["map"], cli["target"], cli["jerk"]]


def test_gradient_matches_central_differences():
    bev, state, actions, target = scene(2)
    out = tarmac.cost(bev, state, actions, target)
    eps = 1e-6
    numeric = np.zeros_like(actions)
    for k in range(actions.shape[0]):
        for j in range(2):
            up, down = actions.copy(), actions.copy()
            up[k, j] += eps
            down[k, j] -= eps
            numeric[k, j] = (tarmac.cost(bev, state, up, target)["cost"]
                             - tarmac.cost(bev, state, down, target)["cost"]) / (2 * eps)
    np.testing.assert_allclose(out["grad"], numeric, rtol=1e-4, atol=1e-5)


def test_a_batch_equals_its_elements():
    scenes = [scene(s) for s in range(5)]
    batch = tarmac.cost(*(np.stack(x) for x in zip(*scenes)))
    assert batch["cost"].shape == (5,) and batch["grad"].shape == (5, 10, 2)
    for i, s in enumerate(scenes):
        one = tarmac.cost(*s)
        assert one["cost"] == batch["cost"][i]
        assert (one["grad"] == batch["grad"][i]).all()


def test_bad_input_is_refused_clearly():
    bev, state, actions, target = scene(3)
    with pytest.raises(TypeError, match="uint8"):
        tarmac.cost(bev.astype(np.float32), state, actions, target)
    bad = bev.copy()
    bad[2, 5, 7] = 3
    with pytest.raises(ValueError, match=r"bev\[0, 2, 5, 7\] is 3"):
        tarmac.cost(bad, state, actions, target)
    with pytest.raises(ValueError, match="state"):
        tarmac.cost(bev, state[:3], actions, target)
    with pytest.raises(ValueError, match="12 class weights for a 3-channel"):
        tarmac.cost(bev[:3], state, actions, target)
    with pytest.raises(ValueError, match="target_weights"):
        tarmac.cost(bev, state, actions, target, target_weights={"locaton": 1.0})
    with pytest.raises(tarmac.TarmacError, match="actions"):
        tarmac.cost(bev, state, np.full_like(actions, np.nan), target)
    with pytest.raises(ValueError, match="batch sizes differ"):
        tarmac.cost(np.stack([bev, bev]), np.stack([state]), np.stack([actions, actions]),
                    np.stack([target, target]))
    # A non-contiguous view is copied, not misread.
    wide = np.zeros((12, 48, 96), np.uint8)
    wide[:, :, ::2] = bev
    assert tarmac.cost(wide[:, :, ::2], state, actions, target)["cost"] == \
        tarmac.cost(bev, state, actions, target)["cost"]


def test_without_breakdown_and_in_float32():
    bev, state, actions, target = scene(4)
    full = tarmac.cost(bev, state, actions, target)
    lean = tarmac.cost(bev, state, actions, target, breakdown=False)
    assert set(lean) == {"cost", "grad", "trajectory"}
    assert lean["cost"] == full["cost"]
    np.testing.assert_array_equal(lean["grad"], full["grad"])
    fast = tarmac.cost(bev, state, actions, target, breakdown=False, precision="f32")
    assert fast["cost"] == pytest.approx(full["cost"], rel=1e-5)
    np.testing.assert_allclose(fast["grad"], full["grad"], rtol=1e-3,
                               atol=1e-3 * np.abs(full["grad"]).max())
    with pytest.raises(ValueError, match="breakdown=False"):
        tarmac.cost(bev, state, actions, target, precision="f32")
    with pytest.raises(ValueError, match="precision 'f16'"):
        tarmac.cost(bev, state, actions, target, breakdown=False, precision="f16")
