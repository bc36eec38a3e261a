"""A tiny PyTorch policy trained through Tarmac's differentiable cost (thesis eq. 5.15 / 5.16)
plus behaviour cloning of the expert, then evaluated closed loop with tarmac.evaluate on a town
it never saw.

    pip install './python[torch]'; python examples/python/train_through_cost.py

It shows the mechanics, not a good driver: a linear-size network on 2,400 expert frames learns
to start and to follow the lane, but also the expert's many stops (a third of its frames), and on
the unseen town it slows down and stays stopped (Leaderboard "blocked"): behaviour cloning's
inertia problem, which more data, a history of frames and the planner as a teacher address.
With the defaults, on random-Town02-5 seed 0 (2-core Xeon): driving score 2.9, blocked on all
five routes, where `tarmac eval --routes random-Town02-5 --seeds 0..1` gives the expert 100.0,
gradient MPC (`mpc`) 84.1 and the shipped behaviour-cloned policy (`policy-bc`) 35.8.
"""

import argparse

import numpy as np
import torch
import torch.nn.functional as F

import tarmac
from tarmac.torch import driving_cost

ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
ap.add_argument("--train-routes", type=int, default=4, help="expert drives on Town01 routes")
ap.add_argument("--iterations", type=int, default=300)
ap.add_argument("--eval-routes", default="random-Town02-5", help="an unseen town")
ap.add_argument("--out", default="out/eval-tiny-policy")
args = ap.parse_args()
T = 10  # the plan's horizon, as the MPC's

# 1. The expert drives training routes; every step keeps the percept and the expert's action.
env = tarmac.DriveEnv(routes="random-Town01-20", privileged=True, max_episode_steps=600)
bevs, speeds, targets, expert_actions = [], [], [], []
for route in range(args.train_routes):
    obs, info = env.reset(seed=100, options={"route": route})
    expert, done = tarmac.Agent("expert", info["episode_seed"]), False
    while not done:
        action = expert.act(env.native)
        bevs.append(obs["bev"]), speeds.append(obs["ego"][3]), targets.append(obs["target"][:3])
        expert_actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
bevs, targets = np.stack(bevs), np.stack(targets).astype(np.float64)
speeds = np.array(speeds, dtype=np.float64)
expert_actions = torch.tensor(np.array(expert_actions), dtype=torch.float32)
print(f"{len(bevs)} expert frames from {args.train_routes} Town01 routes")


# 2. The policy: a pooled BEV, the speed and the target in, T actions out.
class Policy(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(12 * 24 * 24 + 4, 256), torch.nn.ReLU(),
                                       torch.nn.Linear(256, 2 * T), torch.nn.Tanh())

    def forward(self, bev, speed, target):
        pooled = F.avg_pool2d(bev.float(), 8).flatten(1)
        return self.net(torch.cat([pooled, speed[:, None], target], 1)).reshape(-1, T, 2)


policy = Policy()
opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
rng = np.random.default_rng(0)
for it in range(args.iterations):
    i = rng.choice(len(bevs), 32)
    inputs = (torch.from_numpy(bevs[i]), torch.tensor(speeds[i], dtype=torch.float32),
              torch.tensor(targets[i], dtype=torch.float32))
    actions = policy(*inputs)
    state = np.stack([np.zeros_like(speeds[i])] * 3 + [speeds[i]], axis=1)
    cost = driving_cost(actions, bevs[i], state, targets[i]).mean() / 1000.0
    cloning = F.mse_loss(actions[:, 0], expert_actions[i])
    loss = 0.1 * cost + 100.0 * cloning
    opt.zero_grad(), loss.backward(), opt.step()
    if it % 50 == 0 or it == args.iterations - 1:
        print(f"iteration {it}: cost/1000 {cost.item():.3f}, cloning {cloning.item():.4f}")


# 3. Closed loop on the unseen town, Leaderboard 1.0 tables written as tarmac eval writes them.
@torch.no_grad()
def drive(obs):
    speed = torch.tensor([obs["ego"][3]], dtype=torch.float32)
    target = torch.tensor(obs["target"][None, :3], dtype=torch.float32)
    acc, steer = policy(torch.from_numpy(obs["bev"][None]), speed, target)[0, 0].tolist()
    return acc, steer


run = tarmac.evaluate(drive, args.eval_routes, seeds=range(1), out=args.out, name="tiny-policy")
report = run["report"]
print(open(run["tables"]).read() if run.get("tables") else report)
