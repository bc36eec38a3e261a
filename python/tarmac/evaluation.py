"""``tarmac.evaluate``: Leaderboard 1.0 evaluation of a Python policy (or a registry agent) with
the runner of ``tarmac eval``.

The result files are the CLI's: one JSON per route × seed under ``OUT/runs/``, with the same
names, the same episode seeds and the same worlds, and for an unsharded run the merged
``results.md``, ``results.csv`` and ``results.json``. A run resumes: tasks whose file exists are
skipped. ``shard="I/N"`` (or the CLI's environment variables) runs one shard; merge the
shards with ``tarmac eval merge OUT``.

A policy is a callable ``policy(obs) -> (acc, steer)`` on ``tarmac.DriveEnv``'s observation
dict (``bev``, ``ego``, ``target``, ``radar``, ``situation``), called once per 50 ms step. It is
called from the runner's threads (one episode per thread, ``jobs`` of them) holding the GIL; a
policy that keeps state between steps must keep it per episode, or run with ``jobs=1``. Its
first exception stops the run and is raised here; no result is written for the episodes it
interrupted.
"""

from __future__ import annotations

import os
from typing import Callable, Sequence

from tarmac import _native


def _seed_range(seeds) -> str:
    if isinstance(seeds, str):
        return seeds
    if isinstance(seeds, bool):
        raise TypeError("seeds must be an int, a range, a list of consecutive ints or 'A..B'")
    if isinstance(seeds, int):
        return str(seeds)
    if isinstance(seeds, range):
        if seeds.step != 1:
            raise ValueError(f"seeds {seeds}: only ranges with step 1 are supported")
        if len(seeds) == 0:
            raise ValueError(f"seeds {seeds} is empty")
        return f"{seeds.start}..{seeds.stop}"
    if isinstance(seeds, Sequence):
        values = [int(s) for s in seeds]
        if not values or values != list(range(values[0], values[0] + len(values))):
            raise ValueError(f"seeds {list(seeds)}: expected consecutive integers")
        return f"{values[0]}..{values[-1] + 1}"
    raise TypeError(f"seeds must be an int, a range, a list or 'A..B', got {type(seeds).__name__}")


def evaluate(policy: str | Callable, routes: str = "lb1-devtest", seeds=range(1), *,
             traffic: str = "regular", out: str | os.PathLike = "out/eval", jobs: int = 0,
             shard: str | None = None, name: str | None = None,
             halt_on_collision: bool = False, bev_size: int = 192,
             meters_per_pixel: float = 0.2, channels: list[str] | None = None,
             assets: str | None = None) -> dict:
    """Runs ``policy`` over ``routes`` × ``seeds`` at ``traffic`` into ``out`` (module docs).

    ``policy``: a registry agent's name (``tarmac.agents()``) or a callable. ``name``: the
    agent name the result files carry for a callable (default: its ``__name__``). ``jobs``:
    episodes at once (0: one per core). ``bev_size``, ``meters_per_pixel``, ``channels``: the
    callable's observation, as in ``DriveEnv``.

    Returns the run's counts (``total``, ``in_shard``, ``skipped``, ``ran``), where the results
    are (``runs``) and, unsharded, the merged ``report`` (the content of ``results.json``).
    """
    if not isinstance(policy, str) and not callable(policy):
        raise TypeError(f"policy must be a registry agent's name or a callable, got {type(policy).__name__}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0:
        raise ValueError(f"jobs must be a non-negative int, got {jobs!r}")
    return _native.evaluate(policy, routes, os.fspath(out), seeds=_seed_range(seeds),
                            traffic=traffic, name=name, jobs=jobs, shard=shard,
                            halt_on_collision=halt_on_collision, size=bev_size,
                            meters_per_pixel=meters_per_pixel, channels=channels,
                            assets=assets)
