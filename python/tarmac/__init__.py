"""Tarmac from Python: the driving environment (``tarmac/Drive-v0``), the driver registry and its
agents, and the differentiable driving cost, over Tarmac's Rust core (``tarmac._native``)."""

import gymnasium

from tarmac._native import Agent, TarmacError, agents, version
from tarmac.costs import cost
from tarmac.env import DriveEnv
from tarmac.evaluation import evaluate
from tarmac.vector import VectorEnv

__all__ = ["Agent", "DriveEnv", "TarmacError", "agents", "cost", "evaluate", "version", "VectorEnv"]
__version__ = version()

if "tarmac/Drive-v0" not in gymnasium.registry:
    gymnasium.register(id="tarmac/Drive-v0", entry_point="tarmac.env:DriveEnv")
