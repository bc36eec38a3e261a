"""``tarmac.VectorEnv`` against ``n`` single ``DriveEnv``s: the same seeds give the same
observations, rewards, endings and infos step for step, across next-step autoresets."""

import numpy as np
import pytest

import tarmac

SUITE = "random-Town01-20"


def singles_like(n, **kw):
    """``n`` single environments driven as Gymnasium's SyncVectorEnv drives them (next-step
    autoreset: the step after an ending resets the environment with no seed)."""
    envs = [tarmac.DriveEnv(routes=SUITE, route=i, **kw) for i in range(n)]

    def reset(seed):
        out = [env.reset(seed=seed + i) for i, env in enumerate(envs)]
        return [o for o, _ in out], [info for _, info in out]

    ended = [False] * n

    def step(actions):
        results = []
        for i, env in enumerate(envs):
            if ended[i]:
                obs, info = env.reset()
                results.append((obs, 0.0, False, False, info))
                ended[i] = False
            else:
                obs, r, term, trunc, info = env.step(actions[i])
                ended[i] = term or trunc
                results.append((obs, r, term, trunc, info))
        return results

    return envs, reset, step


def test_vector_env_equals_single_envs_step_for_step_across_autoresets():
    n, kw = 3, dict(bev_size=48, max_episode_steps=25)
    venv = tarmac.VectorEnv(n, routes=SUITE, **kw)
    envs, reset, step = singles_like(n, **kw)
    assert venv.metadata["autoreset_mode"] == tarmac.vector.AutoresetMode.NEXT_STEP
    vobs, vinfo = venv.reset(seed=11)
    sobs, sinfo = reset(11)
    for i in range(n):
        for key in sobs[i]:
            np.testing.assert_array_equal(vobs[key][i], sobs[i][key])
        assert vinfo["episode_seed"][i] == sinfo[i]["episode_seed"]
    rng = np.random.default_rng(3)
    resets = 0
    for t in range(60):
        actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        singles = step(actions)
        for i, (obs, r, term, trunc, info) in enumerate(singles):
            for key in obs:
                np.testing.assert_array_equal(vobs[key][i], obs[key], err_msg=f"step {t} env {i} {key}")
            assert vrew[i] == r and vterm[i] == term and vtrunc[i] == trunc, (t, i)
            assert vinfo["steps"][i] == info["steps"] and vinfo["seed"][i] == info["seed"]
            if "episode" in info:
                assert vinfo["_episode"][i]
                assert vinfo["episode"]["state_hash"][i] == info["episode"]["state_hash"]
            resets += info["steps"] == 0
        assert venv.observation_space.contains(vobs)
    assert resets >= n, "every environment autoreset at least once"
    for i in range(n):
        assert venv.state_hash(i) == envs[i].state_hash()


def test_same_step_autoreset_equals_single_envs_reset_at_once():
    n, kw = 2, dict(bev_size=32, max_episode_steps=15)
    venv = tarmac.VectorEnv(n, routes=SUITE, autoreset_mode="SameStep", **kw)
    envs = [tarmac.DriveEnv(routes=SUITE, route=i, **kw) for i in range(n)]
    vobs, _ = venv.reset(seed=4)
    for i, env in enumerate(envs):
        env.reset(seed=4 + i)
    rng = np.random.default_rng(9)
    endings = 0
    for t in range(40):
        actions = rng.uniform(-1, 1, (n, 2))
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        for i, env in enumerate(envs):
            obs, r, term, trunc, info = env.step(actions[i])
            assert (vrew[i], vterm[i], vtrunc[i]) == (r, term, trunc), (t, i)
            if term or trunc:
                endings += 1
                assert vinfo["_final_obs"][i]
                np.testing.assert_array_equal(vinfo["final_obs"][i]["bev"], obs["bev"])
                assert vinfo["final_info"]["episode"]["state_hash"][i] == info["episode"]["state_hash"]
                obs, info = env.reset()
                assert vinfo["steps"][i] == 0
            for key in obs:
                np.testing.assert_array_equal(vobs[key][i], obs[key], err_msg=f"{t} {i} {key}")
    assert endings >= n


def test_copy_false_returns_the_buffers_the_next_step_overwrites():
    venv = tarmac.VectorEnv(2, routes=SUITE, bev_size=32, copy=False)
    obs, _ = venv.reset(seed=0)
    obs2, *_ = venv.step(np.ones((2, 2)))
    assert obs2["ego"] is obs["ego"] and obs2["bev"] is obs["bev"]
    copied = tarmac.VectorEnv(2, routes=SUITE, bev_size=32)
    a, _ = copied.reset(seed=0)
    b, *_ = copied.step(np.ones((2, 2)))
    assert a["ego"] is not b["ego"]


def test_vector_env_rejects_bad_arguments():
    with pytest.raises(ValueError, match="1 to"):
        tarmac.VectorEnv(0)
    with pytest.raises(TypeError):
        tarmac.VectorEnv("two")
    with pytest.raises(ValueError, match="env_routes has 1 entries"):
        tarmac.VectorEnv(2, env_routes=[0])
    with pytest.raises(ValueError, match="route index 99"):
        tarmac.VectorEnv(1, env_routes=[99])
    venv = tarmac.VectorEnv(2, bev_size=32)
    with pytest.raises(tarmac.TarmacError, match="reset"):
        venv.step(np.zeros((2, 2)))
    venv.reset(seed=1)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="not finite"):
        venv.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))
    with pytest.raises(ValueError, match="seeds"):
        venv.reset(seed=[1, 2, 3])
