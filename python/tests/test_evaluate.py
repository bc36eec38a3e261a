"""``tarmac.evaluate`` against ``tarmac eval`` and ``DriveEnv``: a registry agent writes the
CLI's result files, a Python policy scores as it drives in the environment, runs resume, and a
failing policy stops the run without writing a result."""

import json
import math
import os
import pathlib
import subprocess

import pytest

import tarmac

ROOT = pathlib.Path(__file__).resolve().parents[2]
SUITE = "random-Town01-20"
TIMING = ("compute_ms_mean", "compute_ms_max", "wall_s")


def results(out):
    """The result files under ``out/runs`` by relative path, without their timing fields."""
    found = {}
    for path in sorted((out / "runs").rglob("*.json")):
        data = json.loads(path.read_text())
        found[str(path.relative_to(out))] = {k: v for k, v in data.items() if k not in TIMING}
    return found


def pursuit(obs):
    """Steers at the route target and tracks the desired speed (a real, if simple, policy)."""
    x, y, _, v_des = (float(t) for t in obs["target"])
    v = float(obs["ego"][3])
    steer = max(-1.0, min(1.0, 1.5 * math.atan2(y, max(x, 0.5))))
    return max(-1.0, min(1.0, 0.5 * (v_des - v))), steer


def test_evaluate_of_the_expert_writes_the_result_files_of_tarmac_eval(tmp_path):
    binary = os.environ.get("TARMAC_BIN", str(ROOT / "target" / "debug" / "tarmac"))
    if not os.path.exists(binary):
        subprocess.run(["cargo", "build", "-p", "tarmac"], cwd=ROOT, check=True)
    cli, py = tmp_path / "cli", tmp_path / "py"
    subprocess.run([binary, "eval", "--agent", "expert", "--routes", SUITE, "--shard", "1/20",
                    "--seeds", "0..2", "--jobs", "2", "--out", str(cli)],
                   cwd=ROOT, check=True, capture_output=True)
    run = tarmac.evaluate("expert", SUITE, range(2), out=py, shard="1/20", jobs=2)
    assert (run["total"], run["in_shard"], run["ran"], run["skipped"]) == (40, 2, 2, 0)
    want, got = results(cli), results(py)
    assert len(got) == 2 and got == want
    again = tarmac.evaluate("expert", SUITE, "0..2", out=py, shard="1/20")
    assert (again["ran"], again["skipped"]) == (0, 2), "a second run resumes and skips both"


def test_a_python_policy_scores_as_it_drives_in_drive_env(tmp_path):
    kw = dict(bev_size=32, meters_per_pixel=1.0)
    run = tarmac.evaluate(pursuit, SUITE, range(1), out=tmp_path, jobs=1,
                          shard="2/20", **kw)
    assert run["agent"] == "pursuit" and run["ran"] == 1 and "report" not in run
    ((_, result),) = results(tmp_path).items()
    env = tarmac.DriveEnv(routes=SUITE, route=2, **kw)
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(pursuit(obs))
        done = terminated or truncated
    episode = info["episode"]
    for key in ("state_hash", "steps", "route_completion", "driving_score", "end",
                "episode_seed"):
        assert episode[key] == result[key], key
    assert result["agent"] == "pursuit" and result["route_completion"] > 50


def test_an_unsharded_run_merges_its_tables(tmp_path):
    run = tarmac.evaluate(lambda obs: (-1.0, 0.0), "random-Town01-2", 0, out=tmp_path,
                          name="brake", **dict(bev_size=16, meters_per_pixel=2.0))
    assert run["ran"] == 2 and (tmp_path / "results.md").exists()
    assert run["report"]["files"] == 2


def test_a_failing_policy_stops_the_run_and_its_exception_is_raised(tmp_path):
    calls = []

    def broken(obs):
        calls.append(1)
        if len(calls) > 10:
            raise RuntimeError("policy bug")
        return 0.0, 0.0

    with pytest.raises(RuntimeError, match="policy bug"):
        tarmac.evaluate(broken, SUITE, range(1), out=tmp_path, jobs=1, shard="3/20",
                        bev_size=16, meters_per_pixel=2.0)
    assert not list(tmp_path.rglob("*.json")), "no result for the interrupted episode"
    with pytest.raises(TypeError, match="two numbers"):
        tarmac.evaluate(lambda obs: "fast", SUITE, out=tmp_path / "b", shard="3/20",
                        bev_size=16, meters_per_pixel=2.0)
    with pytest.raises(ValueError, match="non-finite"):
        tarmac.evaluate(lambda obs: (math.nan, 0.0), SUITE, out=tmp_path / "c", shard="3/20",
                        bev_size=16, meters_per_pixel=2.0)
    with pytest.raises(TypeError, match="callable"):
        tarmac.evaluate(3, SUITE, out=tmp_path / "d")
    with pytest.raises(tarmac.TarmacError, match="unknown agent"):
        tarmac.evaluate("mcp", SUITE, out=tmp_path / "e")
    with pytest.raises(ValueError, match="empty"):
        tarmac.evaluate("expert", SUITE, range(0), out=tmp_path / "f")


def test_ctrl_c_stops_the_run_and_keeps_only_whole_results(tmp_path):
    import signal
    import threading
    import time

    signal.signal(signal.SIGINT, signal.default_int_handler)

    def slow_brake(obs):
        time.sleep(0.001)  # 3,600 braking steps before "blocked": seconds per episode
        return -1.0, 0.0

    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    start = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            tarmac.evaluate(slow_brake, "random-Town01-2", 0, out=tmp_path, jobs=1,
                            name="brake", bev_size=16, meters_per_pixel=2.0)
    finally:
        timer.cancel()  # never a stray interrupt into the rest of the session
    assert time.monotonic() - start < 30
    written = results(tmp_path)
    assert len(written) < 2, "the interrupt came before both episodes ended"
    run = tarmac.evaluate(lambda obs: (-1.0, 0.0), "random-Town01-2", 0, out=tmp_path,
                          name="brake", bev_size=16, meters_per_pixel=2.0)
    assert (run["ran"], run["skipped"]) == (2 - len(written), len(written))
