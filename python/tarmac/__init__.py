"""Tarmac from Python, over its Rust core (``tarmac._native``): the driving environment
(``tarmac/Drive-v0``) and its vector form, the driver registry and its agents, the planners, the
differentiable driving cost (``tarmac.torch`` for PyTorch), closed-loop evaluation of Python
policies, and the collected datasets (``tarmac.data``)."""

import gymnasium

from tarmac._native import Agent, TarmacError, agents, version
from tarmac.costs import cost
from tarmac.env import DriveEnv
from tarmac.evaluation import evaluate
from tarmac.planners import GradCem, GradientMPC, Mppi
from tarmac.vector import VectorEnv

__all__ = ["Agent", "DriveEnv", "GradCem", "GradientMPC", "Mppi", "TarmacError", "VectorEnv",
           "agents", "cost", "evaluate", "version"]
__version__ = version()

if "tarmac/Drive-v0" not in gymnasium.registry:
    gymnasium.register(id="tarmac/Drive-v0", entry_point="tarmac.env:DriveEnv")
