"""PPO (Stable-Baselines3) on tarmac/Drive-v0 through tarmac.VectorEnv: a short, real run that
trains a small network on a coarse BEV and the route target, and reports the mean return of
the first and the last rollouts.

    pip install './python[torch]' 'stable-baselines3>=2.3'
    python examples/python/ppo.py [--steps 8192]

Stable-Baselines3 speaks the Gymnasium 0.x vector API; ``SB3VecEnv`` below adapts
``tarmac.VectorEnv`` in same-step autoreset mode to it (each ending's last observation in the
info, as SB3 expects). A short run shows the return moving (on a 2-core Xeon, ``--steps 49152``
took 3 minutes and the mean return of the last 30 episodes was 15 times that of the first
30); driving well takes millions of steps.
"""

import argparse

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

import tarmac


class SB3VecEnv(VecEnv):
    """tarmac.VectorEnv (in same-step autoreset mode) under Stable-Baselines3's VecEnv API."""

    def __init__(self, venv: tarmac.VectorEnv):
        assert venv.autoreset_mode == AutoresetMode.SAME_STEP
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions = None
        self._returns = np.zeros(venv.num_envs)
        self._lengths = np.zeros(venv.num_envs, dtype=int)

    def reset(self):
        obs, _ = self.venv.reset(seed=self._seeds[0])
        self._seeds = [None] * self.num_envs
        return obs

    def step_async(self, actions):
        self._actions = np.clip(actions, -1, 1)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        done = terminated | truncated
        self._returns += rewards
        self._lengths += 1
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos[i]["episode"] = {"r": float(self._returns[i]), "l": int(self._lengths[i])}
            self._returns[i], self._lengths[i] = 0.0, 0
        return obs, rewards.astype(np.float32), done, infos

    def close(self):
        pass

    def get_attr(self, name, indices=None):
        return [getattr(self.venv, name)] * self.num_envs

    def set_attr(self, name, value, indices=None):
        setattr(self.venv, name, value)

    def env_method(self, name, *args, indices=None, **kwargs):
        return [getattr(self.venv, name)(*args, **kwargs)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
ap.add_argument("--steps", type=int, default=8192)
ap.add_argument("--envs", type=int, default=4)
args = ap.parse_args()

venv = tarmac.VectorEnv(args.envs, routes="random-Town01-20", bev_size=48, meters_per_pixel=0.8,
                        channels=["road", "route_lanes", "vehicles", "pedestrians"],
                        max_episode_steps=400, autoreset_mode=AutoresetMode.SAME_STEP)
env = SB3VecEnv(venv)
env.seed(0)
model = PPO("MultiInputPolicy", env, n_steps=256, batch_size=256, learning_rate=3e-4, seed=0,
            verbose=0)
returns = []


def record(locals_, _globals):
    for info in locals_["infos"]:
        if "episode" in info:
            returns.append(info["episode"]["r"])
    return True


model.learn(total_timesteps=args.steps, callback=record)
k = max(1, len(returns) // 4)
print(f"{len(returns)} episodes; mean return of the first {k}: {np.mean(returns[:k]):.4f}, "
      f"of the last {k}: {np.mean(returns[-k:]):.4f}")
