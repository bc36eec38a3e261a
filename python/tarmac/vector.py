"""``tarmac.VectorEnv``: ``n`` driving environments stepped together on Rust threads.

A native Gymnasium ``VectorEnv``: one call steps every world on Rust threads with the GIL
released, and the observations are written into arrays allocated once (``copy=True``, the
default, returns copies of them, as Gymnasium's own vector envs do; ``copy=False`` returns the
arrays themselves, which the next ``step`` overwrites).

Autoreset is Gymnasium's default, ``AutoresetMode.NEXT_STEP``: the step after an environment's
episode ended resets it instead of applying its action, with reward 0, ``terminated`` and
``truncated`` false and the reset's info. ``autoreset_mode=AutoresetMode.SAME_STEP`` (what
Stable-Baselines3 and other Gymnasium 0.x-style learners expect) resets it in the step that
ended it: the observation is the new episode's first, ``info["final_obs"]`` and
``info["final_info"]`` hold the ending's. Environment ``i`` is exactly a ``tarmac.DriveEnv``
reset with ``seed + i`` (or ``seed[i]``) and, after each of its episodes, reset with no seed, as
Gymnasium's ``SyncVectorEnv`` would drive it in the same mode: ``VectorEnv(n)`` equals ``n``
single environments, step for step.

Observations, actions and rewards are ``DriveEnv``'s, batched; environment ``i`` drives route
index ``env_routes[i]`` of the suite (default ``i`` modulo the number of routes).
"""

from __future__ import annotations

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector import VectorEnv as GymVectorEnv
from gymnasium.vector.utils import batch_space

from tarmac import _native
from tarmac.env import observation_space, action_space


_SEED_KEYS = ("seed", "episode_seed")


def _unsigned_seeds(info: dict) -> dict:
    """``info`` with its seeds (full 64-bit unsigned integers) as ``np.uint64``, so that
    Gymnasium batches them into ``uint64`` arrays rather than overflowing ``int64`` ones."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            value = _unsigned_seeds(value)
        elif key in _SEED_KEYS:
            value = np.uint64(value)
        out[key] = value
    return out


class VectorEnv(GymVectorEnv):
    """The vector environment (module docs)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        routes: str = "random-Town01-20",
        env_routes: list[int] | None = None,
        traffic: str = "regular",
        bev_size: int = 192,
        meters_per_pixel: float = 0.2,
        channels: list[str] | None = None,
        reward: str = "progress-penalty",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        copy: bool = True,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        assets: str | None = None,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise TypeError(f"num_envs must be an int, got {type(num_envs).__name__}")
        self.native = _native.VectorEnv(
            int(num_envs), routes=routes, traffic=traffic, size=bev_size,
            meters_per_pixel=meters_per_pixel, channels=channels, reward=reward,
            max_steps=max_episode_steps,
            env_routes=None if env_routes is None else [int(r) for r in env_routes],
            assets=assets,
        )
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode {mode}: expected NEXT_STEP or SAME_STEP")
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.num_envs = self.native.num_envs
        self.render_mode = render_mode
        self.copy = copy
        self.single_observation_space = observation_space(self.native.bev_shape)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._buffers = self.native.buffers()
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._ended = np.zeros(self.num_envs, dtype=bool)

    def _observation(self) -> dict:
        if self.copy:
            return {k: v.copy() for k, v in self._buffers.items()}
        return dict(self._buffers)

    def _infos(self, per_env: list[dict]) -> dict:
        """Gymnasium's vector info (``VectorEnv._add_info`` of every environment's info), with the
        keys every environment has and whose values are not dicts batched at once."""
        def flat(info):
            return [k for k, v in info.items() if k != "final_obs" and not isinstance(v, dict)]

        keys = flat(per_env[0])
        if any(flat(info) != keys for info in per_env[1:]):
            keys = []
        n = self.num_envs
        infos: dict = {}
        for key in keys:
            values = [info[key] for info in per_env]
            if key in _SEED_KEYS:
                column = np.array(values, dtype=np.uint64)
            elif type(values[0]) in (int, float, bool):
                column = np.array(values, dtype=type(values[0]))
            else:
                column = np.empty(n, dtype=object)
                for i, v in enumerate(values):
                    column[i] = v
            infos[key] = column
            infos["_" + key] = np.ones(n, dtype=bool)
        batched = set(keys)
        for i, info in enumerate(per_env):
            rest = {k: v for k, v in info.items() if k not in batched}
            if rest:
                infos = self._add_info(infos, _unsigned_seeds(rest), i)
        return infos

    def _next_seed(self, i: int) -> int:
        """What ``DriveEnv.reset(seed=None)`` draws: a seed from the environment's generator."""
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(None)
        return int(self._rngs[i].integers(0, 2**63))

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None:
            seeds = [self._next_seed(i) for i in range(n)]
        else:
            seeds = [seed + i for i in range(n)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != n:
                raise ValueError(f"{len(seeds)} seeds for {n} environments")
            for i, s in enumerate(seeds):
                if s is None:
                    seeds[i] = self._next_seed(i)
                else:
                    self._rngs[i], _ = seeding.np_random(int(s))
        routes = (options or {}).get("route")
        if routes is not None and isinstance(routes, (int, np.integer)):
            routes = [int(routes)] * n
        infos = self.native.reset([int(s) for s in seeds],
                                  None if routes is None else [int(r) for r in routes])
        self._ended[:] = False
        return self._observation(), self._infos(infos)

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        seeds = [self._next_seed(i) if self._ended[i] else 0 for i in range(self.num_envs)]
        rewards, terminated, truncated, infos = self.native.step(np.ascontiguousarray(a), seeds)
        ended = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            index = [int(i) for i in np.flatnonzero(ended)]
            final = {k: v[index].copy() for k, v in self._buffers.items()}
            fresh = self.native.reset_envs(index, [self._next_seed(i) for i in index])
            for k, (i, reset_info) in enumerate(zip(index, fresh)):
                final_obs = {key: value[k] for key, value in final.items()}
                infos[i] = {"final_obs": final_obs, "final_info": infos[i], **reset_info}
            ended[:] = False
        self._ended = ended
        return self._observation(), rewards, terminated, truncated, self._infos(infos)

    def render(self):
        if self.render_mode == "rgb_array":
            return tuple(self.native.render(i) for i in range(self.num_envs))
        return None

    def state_hash(self, i: int) -> str:
        """Environment ``i``'s world state hash (hex), as ``tarmac eval`` reports it."""
        return self.native.state_hash(i)
