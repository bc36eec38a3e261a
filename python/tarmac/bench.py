"""``python -m tarmac.bench [--json]``: the Python package's throughput on this machine.

- ``env.steps_per_s``: one ``DriveEnv`` stepped with random actions, the full 12 × 192 × 192
  BEV delivered to NumPy every step (resets included when an episode ends);
- ``vector_env.steps_per_s`` at ``n`` = 1, 2 and 8: environment steps per second of a
  ``VectorEnv`` (``n`` per call), same observation, with Gymnasium's info merging, the
  observations copied out (``copy=True``, the default) and, at ``n`` = 8, not (``copy=False``);
- ``cost.calls_per_s``: ``tarmac.cost`` on one 12 × 192 × 192 frame with T = 10 (the shape of
  ``tarmac bench cost``), and per batch element at B = 32, exact with the breakdown (the
  default) and in the fast form ``DrivingCost`` uses (``float32``, no breakdown); with
  ``--tarmac-bin`` (or ``$TARMAC_BIN``) also the Rust ``cost.eval`` of ``tarmac bench cost
  --json`` measured in the same run, and the time per fast call beyond it (the frame's
  preparation, which the Rust bench does once, and the crossing into Python).

Each record names the CPU model. Peers (MetaDrive, highway-env) are timed by
``../shared/peers/peer_sim_throughput.py`` in the same sitting; BENCHMARKS.md has the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time

import numpy as np

import tarmac

SUITE = "random-Town01-20"


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _timed(run, min_seconds: float) -> tuple[int, float]:
    """Calls ``run()`` (which returns a work count) until ``min_seconds`` have passed."""
    work, start = 0, time.perf_counter()
    while True:
        work += run()
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return work, elapsed


def bench_env(seconds: float) -> dict:
    env = tarmac.DriveEnv(routes=SUITE)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    state = {"episode": 0}

    def run():
        for _ in range(50):
            _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2))
            if term or trunc:
                state["episode"] += 1
                env.reset(seed=state["episode"])
        return 50

    run()  # warm-up: the town's road view and the first frames
    steps, elapsed = _timed(run, seconds)
    return {"bench": "env.steps_per_s", "value": steps / elapsed, "unit": "steps/s",
            "bev": [12, 192, 192], "steps": steps}


def bench_vector(n: int, seconds: float, copy: bool = True) -> dict:
    venv = tarmac.VectorEnv(n, routes=SUITE, copy=copy)
    rng = np.random.default_rng(0)
    venv.reset(seed=0)

    def run():
        for _ in range(10):
            venv.step(rng.uniform(-1, 1, (n, 2)))
        return 10 * n

    run()
    steps, elapsed = _timed(run, seconds)
    return {"bench": "vector_env.steps_per_s", "n": n, "value": steps / elapsed,
            "unit": "env steps/s", "bev": [12, 192, 192], "threads": os.cpu_count(),
            "copy": copy, "steps": steps}


def _synthetic_cost_inputs(b: int | None):
    rng = np.random.default_rng(1)
    shape = (12, 192, 192) if b is None else (b, 12, 192, 192)
    bev = (rng.random(shape) < 0.2).astype(np.uint8)
    lead = () if b is None else (b,)
    state = np.broadcast_to(np.array([0.0, 0.0, 0.0, 5.0]), lead + (4,)).copy()
    actions = rng.uniform(-0.5, 0.5, lead + (10, 2))
    target = np.broadcast_to(np.array([10.0, 1.0, 0.0]), lead + (3,)).copy()
    return bev, state, actions, target


def bench_cost(seconds: float, batch: int | None, fast: bool = False) -> dict:
    bev, state, actions, target = _synthetic_cost_inputs(batch)
    options = {"breakdown": False, "precision": "f32"} if fast else {}

    def run():
        tarmac.cost(bev, state, actions, target, **options)
        return 1 if batch is None else batch

    run()
    calls, elapsed = _timed(run, seconds)
    record = {"bench": "cost.calls_per_s", "value": calls / elapsed, "unit": "evaluations/s",
              "us_per_evaluation": 1e6 * elapsed / calls, "bev": [12, 192, 192], "T": 10,
              "precision": "f32" if fast else "f64", "breakdown": not fast}
    if batch is not None:
        record["batch"] = batch
    return record


def rust_cost_us(binary: str) -> float | None:
    """``cost.eval`` (µs) of ``tarmac bench cost --json``."""
    out = subprocess.run([binary, "bench", "cost", "--json"], check=True, capture_output=True,
                         text=True).stdout
    for line in out.splitlines():
        rec = json.loads(line)
        if rec.get("bench") == "cost.eval":
            return float(rec["value"])
    return None


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m tarmac.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="one JSON object per result")
    ap.add_argument("--seconds", type=float, default=5.0, help="time per bench (default 5)")
    ap.add_argument("--tarmac-bin", default=os.environ.get("TARMAC_BIN"),
                    help="the tarmac CLI, to time the Rust cost in the same run")
    args = ap.parse_args(argv)
    cpu = cpu_model()
    records = [bench_env(args.seconds)]
    records += [bench_vector(n, args.seconds) for n in (1, 2, 8)]
    records.append(bench_vector(8, args.seconds, copy=False))
    fast = bench_cost(args.seconds, None, fast=True)
    records += [bench_cost(args.seconds, None), bench_cost(args.seconds, 32), fast,
                bench_cost(args.seconds, 32, fast=True)]
    if args.tarmac_bin:
        rust = rust_cost_us(args.tarmac_bin)
        if rust is not None:
            # The Rust figure evaluates a prepared frame; a Python call also prepares its frame
            # (the weighted map of its BEV), as every new BEV needs.
            records.append({"bench": "cost.python_overhead_us",
                            "value": fast["us_per_evaluation"] - rust, "unit": "µs/call",
                            "rust_cost_eval_us": rust, "precision": "f32"})
    for r in records:
        r["cpu"] = cpu
        r["tarmac_version"] = tarmac.version()
        if args.json:
            print(json.dumps(r), flush=True)
        else:
            extra = (f" (n = {r['n']}, copy = {r['copy']})" if "n" in r
                     else f" ({r['precision']}, B = {r.get('batch', 1)})" if "T" in r else "")
            print(f"{r['bench']}{extra}: {r['value']:.1f} {r['unit']}", flush=True)


if __name__ == "__main__":
    main()
