"""The Python package against its Rust core and the CLI: Gymnasium's checker, determinism, the
registry's agents reproducing `tarmac eval`, and the errors bad input gets."""

import hashlib
import json
import os
import pathlib
import subprocess

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tarmac

ROOT = pathlib.Path(__file__).resolve().parents[2]
SUITE = "random-Town01-20"


def obs_digest(obs):
    h = hashlib.sha256()
    for key in sorted(obs):
        h.update(key.encode())
        h.update(np.ascontiguousarray(obs[key]).tobytes())
    return h.hexdigest()


def test_gymnasium_checker_passes():
    env = gymnasium.make("tarmac/Drive-v0", routes=SUITE, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, _ = env.reset(seed=3)
    assert obs["bev"].shape == (12, 192, 192) and obs["bev"].dtype == np.uint8
    assert set(np.unique(obs["bev"])) <= {0, 1}
    picture = env.render()
    assert picture.shape == (192, 192, 3) and picture.dtype == np.uint8


def test_percept_settings_shape_the_observation():
    env = tarmac.DriveEnv(routes=SUITE, bev_size=64, meters_per_pixel=0.5,
                          channels=["road", "vehicles", "pedestrians"])
    obs, _ = env.reset(seed=0)
    assert obs["bev"].shape == (3, 64, 64)
    assert env.native.channels == ["road", "vehicles", "pedestrians"]
    assert obs["bev"][0].any(), "the ego starts on a road"


def test_same_seed_same_episode_other_seed_other_world():
    def run(seed):
        env = tarmac.DriveEnv(routes=SUITE, bev_size=64)
        rng = np.random.default_rng(7)
        obs, _ = env.reset(seed=seed)
        digests = [obs_digest(obs)]
        for _ in range(60):
            obs, *_ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            digests.append(obs_digest(obs))
        return digests, env.state_hash()

    a, b = run(5), run(5)
    assert a == b
    assert run(6)[1] != a[1]


def cli_result(tmp_path, agent, route):
    """`tarmac eval` of `agent` on route index `route` of the suite, seed 0 (the debug binary the
    workspace tests build, else $TARMAC_BIN)."""
    binary = os.environ.get("TARMAC_BIN", str(ROOT / "target" / "debug" / "tarmac"))
    if not os.path.exists(binary):
        subprocess.run(["cargo", "build", "-p", "tarmac"], cwd=ROOT, check=True)
    out = tmp_path / "eval"
    subprocess.run([binary, "eval", "--agent", agent, "--routes", SUITE, "--shard", f"{route}/20",
                    "--seeds", "0..1", "--jobs", "1", "--out", str(out)],
                   cwd=ROOT, check=True, capture_output=True)
    (path,) = out.glob(f"runs/{agent}/regular/{SUITE}/*.json")
    return json.loads(path.read_text())


def test_the_expert_driven_from_python_reproduces_tarmac_eval(tmp_path):
    env = tarmac.DriveEnv(routes=SUITE, route=1, bev_size=32, meters_per_pixel=1.0,
                          privileged=True)
    obs, info = env.reset(seed=0)
    agent = tarmac.Agent("expert", info["episode_seed"])
    assert agent.privileged
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(agent.act(env.native))
        total += reward
        done = terminated or truncated
    episode = info["episode"]
    want = cli_result(tmp_path, "expert", 1)
    for key in ("state_hash", "steps", "route_completion", "infraction_penalty",
                "driving_score", "end", "episode_seed"):
        assert episode[key] == want[key], key
    assert total == pytest.approx(episode["driving_score"] / 100, abs=0.02)


def test_registry_lists_every_agent():
    names = [a["name"] for a in tarmac.agents()]
    assert {"expert", "mpc", "gradcem", "mppi", "multistart", "policy", "mpc-world"} <= set(names)
    assert [a["privileged"] for a in tarmac.agents() if a["name"] == "expert"] == [True]


def test_bad_input_raises_the_documented_exceptions():
    with pytest.raises(ValueError, match="traffic 'heavy'"):
        tarmac.DriveEnv(routes=SUITE, traffic="heavy")
    with pytest.raises(ValueError, match="channel 'cars'"):
        tarmac.DriveEnv(routes=SUITE, channels=["cars"])
    with pytest.raises(ValueError, match="reward 'fun'"):
        tarmac.DriveEnv(routes=SUITE, reward="fun")
    with pytest.raises(tarmac.TarmacError, match="no-such-suite"):
        tarmac.DriveEnv(routes="no-such-suite")
    with pytest.raises(tarmac.TarmacError, match="unknown agent 'mcp'"):
        tarmac.Agent("mcp")
    env = tarmac.DriveEnv(routes=SUITE, bev_size=32)
    with pytest.raises(tarmac.TarmacError, match="reset"):
        env.step([0.0, 0.0])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not finite"):
        env.step([float("nan"), 0.0])
    with pytest.raises(ValueError, match="shape"):
        env.step([0.0, 0.0, 0.0])
    with pytest.raises(tarmac.TarmacError, match="privileged=True"):
        tarmac.Agent("expert").act(env.native)
    with pytest.raises(ValueError, match="route 99"):
        tarmac.DriveEnv(routes=SUITE, route=99)


def test_truncation_at_max_episode_steps():
    env = tarmac.DriveEnv(routes=SUITE, bev_size=32, max_episode_steps=5)
    env.reset(seed=1)
    flags = [env.step([0.0, 0.0])[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]
    with pytest.raises(tarmac.TarmacError, match="ended"):
        env.step([0.0, 0.0])


def test_a_rust_panic_reaches_python_as_a_tarmac_error():
    with pytest.raises(tarmac.TarmacError, match="internal error.*probe message"):
        tarmac._native._panic_probe("probe message")
    assert issubclass(tarmac.TarmacError, Exception)
