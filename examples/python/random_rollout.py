"""A random-policy rollout in tarmac/Drive-v0: one episode with uniformly random actions,
the Leaderboard scores at its end, and the last BEV saved as a picture.

    python examples/python/random_rollout.py [--seed 0] [--png out/random_last_bev.png]
"""

import argparse
import pathlib

import gymnasium
import numpy as np

import tarmac  # noqa: F401  (registers tarmac/Drive-v0)

ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--png", default="out/random_last_bev.png")
args = ap.parse_args()

env = gymnasium.make("tarmac/Drive-v0", routes="random-Town01-20", render_mode="rgb_array",
                     max_episode_steps=2000)
obs, info = env.reset(seed=args.seed)
print(f"route {info['route']}, seed {info['seed']}; observation bev {obs['bev'].shape}")
total, steps, done = 0.0, 0, False
while not done:
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    total, steps, done = total + reward, steps + 1, terminated or truncated
    for event in info["infractions"]:
        print(f"  t = {info['t']:.2f} s: {event['kind']}")
episode = info.get("episode", {})
print(f"{steps} steps, return {total:.4f}; ended {episode.get('end', 'truncated')}, "
      f"route completion {info['route_completion']:.1f} %, driving score "
      f"{info['driving_score']:.2f}")
picture = env.render()
pathlib.Path(args.png).parent.mkdir(parents=True, exist_ok=True)
try:
    from PIL import Image
except ImportError:
    np.save(pathlib.Path(args.png).with_suffix(".npy"), picture)
    print(f"(Pillow not installed) saved the last BEV as {pathlib.Path(args.png).with_suffix('.npy')}")
else:
    Image.fromarray(picture).save(args.png)
    print(f"saved the last BEV as {args.png}")
