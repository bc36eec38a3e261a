"""``tarmac.DriveEnv``: one ego on the routes of a suite, in Gymnasium's API.

Observation (a ``Dict``):

- ``bev``: ``uint8 [C, H, W]``, the BEV the planners see (0/1 per channel, SPEC §1 layout);
- ``ego``: ``float32 [4]``, the ego's world ``x, y`` (m), heading (rad) and speed (m/s);
- ``target``: ``float32 [4]``, the route target in the ego frame (``x`` forward, ``y`` left, m;
  heading, rad) and the desired speed (m/s);
- ``radar``: ``float32 [8]``, the radar ring's ranges (m, 0 = nothing);
- ``situation``: 0 drive, 1 stop at a red light, 2 turn (the planners' situation rule).

Action: ``Box(-1, 1, (2,))``, ``(acc, steer)``: ``acc > 0`` throttle, ``acc < 0`` brake.

Reward (``reward=``): ``"progress-penalty"`` (default) is the route progress of the step as a
fraction of the route, times the infraction penalty so far (the shape of CaRL's reward; an
episode's rewards sum to about its driving score / 100); ``"progress"`` drops the penalty;
``"driving-score"`` is 0 until the end, then the driving score / 100.

An episode terminates on the Leaderboard 1.0 endings (completed, deviated, blocked, timed out)
and is truncated at ``max_episode_steps``. ``info`` has the time, the scores so far and the
step's infractions; the last step's ``info["episode"]`` has the episode's Leaderboard scores
and ``state_hash``, the keys of a ``tarmac eval`` result file.

``reset(seed=s, options={"route": i})`` builds the world ``tarmac eval --seeds s`` builds for
route ``i`` of the suite, so registry agents (``tarmac.Agent``) driving here reproduce the CLI's
episodes bit for bit.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from tarmac import _native


def observation_space(bev_shape: tuple[int, int, int]) -> spaces.Dict:
    """The observation space of one environment observing a ``(C, H, W)`` BEV."""
    inf = np.float32(np.inf)
    return spaces.Dict(
        {
            "bev": spaces.Box(0, 1, tuple(bev_shape), np.uint8),
            "ego": spaces.Box(-inf, inf, (4,), np.float32),
            "target": spaces.Box(-inf, inf, (4,), np.float32),
            "radar": spaces.Box(0, inf, (8,), np.float32),
            "situation": spaces.Discrete(3),
        }
    )


def action_space() -> spaces.Box:
    """The action space: ``(acc, steer)`` in [-1, 1]²."""
    return spaces.Box(-1.0, 1.0, (2,), np.float32)


class DriveEnv(gymnasium.Env):
    """The driving environment (module docs)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        routes: str = "random-Town01-20",
        route: int = 0,
        traffic: str = "regular",
        bev_size: int = 192,
        meters_per_pixel: float = 0.2,
        channels: list[str] | None = None,
        reward: str = "progress-penalty",
        max_episode_steps: int | None = None,
        privileged: bool = False,
        render_mode: str | None = None,
        assets: str | None = None,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        self.native = _native.Env(
            routes=routes,
            traffic=traffic,
            size=bev_size,
            meters_per_pixel=meters_per_pixel,
            channels=channels,
            reward=reward,
            max_steps=max_episode_steps,
            privileged=privileged,
            assets=assets,
        )
        n_routes = len(self.native.route_ids)
        if not 0 <= route < n_routes:
            raise ValueError(f"route {route}: the suite has {n_routes} routes")
        self.route = route
        self.render_mode = render_mode
        self.observation_space = observation_space(self.native.bev_shape)
        self.action_space = action_space()

    @staticmethod
    def _obs(raw: dict) -> dict:
        raw["situation"] = np.int64(raw["situation"])
        return raw

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**63))
        route = (options or {}).get("route", self.route)
        obs, info = self.native.reset(int(seed), int(route))
        return self._obs(obs), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) (acc, steer), got {a.shape}")
        obs, reward, terminated, truncated, info = self.native.step(float(a[0]), float(a[1]))
        return self._obs(obs), reward, terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self.native.render()
        return None

    def state_hash(self) -> str:
        """The world state hash (hex) of the running episode, as ``tarmac eval`` reports it."""
        return self.native.state_hash()
