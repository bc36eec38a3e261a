#!/usr/bin/env python3
"""The bad-input and fault battery of issue 18, against a built `tarmac` binary.

Every case runs the binary under a memory limit (`RLIMIT_AS`, 4 GB by default) and a wall-clock
limit (10 s), and is classified:

- PANIC  exit 101 or "panicked" on stderr;
- ABORT  killed by SIGABRT / SIGSEGV / SIGBUS (a failed allocation, a stack overflow);
- HANG   still running at the time limit;
- SILENT exit 0 where the input is bad;
- UNCLEAR an error that does not say what it should (the file, the field, the cause);
- LOST   a file the run should have kept, or a special file it should not have replaced;
- ok     anything else the case allows.

It builds its inputs (mutated maps, routes, scenes, cost requests, `.npy`, datasets, model
directories, result files) in a scratch directory, so it needs nothing but the binary and the
repository's assets. Run it on a release build:

    cargo build --release -p tarmac-cli
    python3 tools/battery.py --tarmac target/release/tarmac

It prints one line per failed case and a count per class, and exits 1 if any case failed.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

REPO = Path(__file__).resolve().parent.parent

# What a case allows: a clean error, success, either, or a quiet end on a closed pipe.
ERROR, OK, EITHER, QUIET = "error", "ok", "either", "quiet"


@dataclass
class Case:
    """One invocation of the binary and what it may do."""

    name: str
    args: list[str]
    expect: str = ERROR
    needle: Optional[str] = None  # text the error must contain
    stdout: str = "pipe"  # "pipe", "full" (/dev/full) or "closed"
    check: Optional[Callable[[], Optional[str]]] = None  # extra invariant after the run
    timeout: float = 10.0


@dataclass
class Outcome:
    case: Case
    verdict: str
    detail: str = ""
    seconds: float = 0.0


def limit_memory(limit: int) -> Callable[[], None]:
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        # The Rust runtime ignores SIGPIPE unless told; a closed pipe must still end quietly.
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)

    return apply


def run_case(binary: str, case: Case, memory: int, cwd: Path) -> Outcome:
    stdout: object = subprocess.PIPE
    full = None
    if case.stdout == "full":
        full = open("/dev/full", "wb")
        stdout = full
    start = time.monotonic()
    proc = subprocess.Popen(
        [binary, *case.args],
        stdout=stdout,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        cwd=cwd,
        preexec_fn=limit_memory(memory),
        start_new_session=True,
    )
    if case.stdout == "closed":
        proc.stdout.close()  # the reader is gone before anything is written
    try:
        if case.stdout == "closed":
            err = proc.stderr.read()
            proc.wait(timeout=case.timeout)
            out = b""
        else:
            out, err = proc.communicate(timeout=case.timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return Outcome(case, "HANG", f"over {case.timeout:.0f} s", time.monotonic() - start)
    finally:
        if full:
            full.close()
    seconds = time.monotonic() - start
    rc = proc.returncode
    err_text = err.decode("utf-8", "replace")
    last = err_text.strip().splitlines()[-1:] or [""]
    if rc == 101 or "panicked" in err_text:
        return Outcome(case, "PANIC", last[0], seconds)
    if rc in (-signal.SIGABRT, -signal.SIGSEGV, -signal.SIGBUS, 134, 139) or "memory allocation of" in err_text:
        return Outcome(case, "ABORT", f"rc {rc}: {last[0]}", seconds)
    verdict, detail = "ok", ""
    if case.expect == QUIET:
        if not (rc in (-signal.SIGPIPE, 141, 0) and not err_text.strip()):
            verdict, detail = "UNCLEAR", f"rc {rc}, stderr {err_text.strip()[:200]!r}"
    elif case.expect == OK:
        if rc != 0:
            verdict, detail = "UNCLEAR", f"rc {rc}: {err_text.strip()[:300]}"
    else:
        if rc == 0:
            if case.expect == ERROR:
                verdict, detail = "SILENT", (out or b"").decode("utf-8", "replace")[:200]
        elif rc not in (1, 2) or "error" not in err_text.lower():
            verdict, detail = "UNCLEAR", f"rc {rc}: {err_text.strip()[:300]}"
        elif case.needle and case.needle not in err_text:
            verdict, detail = "UNCLEAR", f"wanted {case.needle!r} in: {err_text.strip()[:300]}"
    if verdict == "ok" and case.check:
        problem = case.check()
        if problem:
            verdict, detail = "LOST", problem
    return Outcome(case, verdict, detail, seconds)


# ---- inputs -------------------------------------------------------------------------------------


def npy_bytes(shape: tuple, descr: str = "|u1", data: bytes = b"", fortran: bool = False) -> bytes:
    dict_text = "{'descr': '%s', 'fortran_order': %s, 'shape': (%s), }" % (
        descr,
        "True" if fortran else "False",
        "".join(f"{d}, " for d in shape),
    )
    header = dict_text + " " * ((64 - (10 + len(dict_text) + 1) % 64) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + data


def write(path: Path, data) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        path.write_text(data)
    else:
        path.write_bytes(data)
    return str(path)


def mutations(text: bytes, rng: random.Random, count: int) -> list[tuple[str, bytes]]:
    """Truncations at spread-out points and single-byte changes of a valid input."""
    out = []
    n = len(text)
    for k in range(1, count + 1):
        cut = n * k // (count + 1)
        out.append((f"truncated@{cut}", text[:cut]))
    for k in range(count):
        pos = rng.randrange(n)
        byte = rng.choice(b"<>\"'=/{}[],:0-9eE.-\x00\xff")
        out.append((f"byte@{pos}={byte:#x}", text[:pos] + bytes([byte]) + text[pos + 1 :]))
    return out


def cost_request(**overrides) -> dict:
    request = {
        "state": [0, 0, 0, 3],
        "actions": [[0.5, 0.1], [0.2, -0.1], [0.0, 0.0]],
        "target": [6, 1, 0.2],
        "weights": [1.0, 2.0],
        "bev": [[[0, 1, 1], [1, 0, 0]], [[0, 0, 1], [1, 1, 0]]],
        "meters_per_pixel": 0.5,
    }
    request.update(overrides)
    return request


# ---- the battery --------------------------------------------------------------------------------


def build_cases(scratch: Path, binary: str, seed: int) -> list[Case]:
    rng = random.Random(seed)
    cases: list[Case] = []
    add = cases.append
    s = scratch
    town01 = (REPO / "assets/maps/Town01.xodr").read_bytes()
    stencil = (REPO / "fuzz/seeds/load_xodr/stencil.xodr").read_bytes()
    routes = (REPO / "fuzz/seeds/parse_routes/two_routes.xml").read_bytes()
    devtest = str(REPO / "assets/routes/lb1_routes_devtest.xml")
    scene = {"town": "Town01", "ego": {"x": 100.0, "y": -2.0, "yaw": 0.0, "v": 5.0}}

    # -- stdout: full, and closed ---------------------------------------------------------------
    scene_file = write(s / "scene.json", json.dumps(scene))
    cost_file = write(s / "cost.json", json.dumps(cost_request()))
    printing = {
        "map info": ["map", "info", "Town01", "--json"],
        "map info text": ["map", "info", "Town02"],
        "route plan": ["route", "plan", "Town01", "--from", "100,-2", "--to", "300,-2", "--json"],
        "drive": ["drive", "Town01", "--traffic", "empty", "--seed", "1", "--json", "--out", str(s / "drive-out")],
        "bev render": ["bev", "render", "--scene", scene_file, "-o", str(s / "b.png"), "--json"],
        "cost eval": ["cost", "eval", "--input", cost_file, "--json"],
        "cost eval text": ["cost", "eval", "--input", cost_file],
        "collect ego": ["collect", "ego", "--episodes", "1", "--max-steps", "20", "--traffic", "empty", "--out", str(s / "collect-out"), "--json"],
        "agents": ["agents"],
        "help": ["--help"],
        "eval help": ["eval", "--help"],
        "version": ["--version"],
    }
    for name, args in printing.items():
        for how, expect, needle in [("full", ERROR, "writing to standard output"), ("closed", QUIET, None)]:
            # Each run its own output directory (collect refuses a directory holding a dataset).
            own = [a.replace("-out", f"-out-{how}") if a.startswith(str(s)) else a for a in args]
            add(Case(f"stdout {how}: {name}", own, expect, needle, stdout=how))

    # -- OpenDRIVE ------------------------------------------------------------------------------
    for label, text in mutations(stencil, rng, 20) + mutations(town01, rng, 10):
        path = write(s / "xodr" / f"{len(cases)}.xodr", text)
        add(Case(f"xodr {label}", ["map", "info", path], EITHER))
    for label, text in [
        ("empty", b""),
        ("no header, no roads", b"<OpenDRIVE></OpenDRIVE>"),
        ("header only", b"<OpenDRIVE><header/></OpenDRIVE>"),
        ("binary", bytes(rng.randrange(256) for _ in range(4096))),
        ("laneSection at -1e9", stencil.replace(b'<laneSection s="0', b'<laneSection s="-1e9', 1)),
        ("NaN geometry", stencil.replace(b'length="', b'length="nan', 1)),
        ("huge length", stencil.replace(b'length="', b'length="1e300', 1)),
        ("deep nesting", b"<OpenDRIVE>" + b"<a>" * 100000 + b"</OpenDRIVE>"),
    ]:
        path = write(s / "xodr" / f"{len(cases)}.xodr", text)
        expect = EITHER if label in ("huge length",) else ERROR
        add(Case(f"xodr {label}: map info", ["map", "info", path], expect, needle=Path(path).name))
        add(Case(f"xodr {label}: map render", ["map", "render", path, "-o", str(s / "r.png"), "--max-side", "64"], expect))
        add(Case(f"xodr {label}: drive", ["drive", path, "--traffic", "empty", "--out", str(s / "d")], expect))
    for name, path in [("missing", s / "nope.xodr"), ("a directory", s), ("/dev/zero", Path("/dev/zero"))]:
        add(Case(f"xodr {name}", ["map", "info", str(path)], ERROR))

    # -- route files ----------------------------------------------------------------------------
    eval_out = s / "eval-routes"
    for label, text in mutations(routes, rng, 15):
        path = write(s / "routes" / f"{len(cases)}.xml", text)
        add(Case(f"routes {label}", ["eval", "--agent", "expert", "--traffic", "empty", "--routes", path, "--out", str(eval_out / str(len(cases)))], EITHER, timeout=30))
    long_line = "<routes><route id=\"0\" town=\"Town01\">" + "".join(
        f'<waypoint x="{100 + i * 0.01}" y="-2"/>' for i in range(16000)
    ) + "</route></routes>"
    long_file = write(s / "routes/long.xml", long_line)
    add(Case("routes: 16,000 waypoints on one line, parsed", ["drive", "Town01", "--route", f"{long_file}:99"], ERROR, "no route with id '99'", timeout=5))
    # Each 1 cm step against the lane's direction plans a loop around the block.
    add(Case("routes: 16,000 waypoints on one line, planned", ["drive", "Town01", "--traffic", "empty", "--route", f"{long_file}:0", "--out", str(s / "d")], EITHER))
    dup = write(s / "routes/dup.xml", "<routes>\n<route id=\"0\" town=\"Town01\">\n<waypoint x=\"0\" y=\"0\"/>\n</route>\n<route id=\"0\" town=\"Town01\">\n<waypoint x=\"1\" y=\"1\"/>\n</route>\n</routes>\n")
    add(Case("routes: duplicate ids (eval)", ["eval", "--agent", "expert", "--routes", dup, "--out", str(s / "dup-out")], ERROR, "repeats the id"))
    add(Case("routes: duplicate ids (drive)", ["drive", "Town01", "--route", f"{dup}:0"], ERROR, "repeats the id"))
    same = write(s / "routes/same.xml", '<routes><route id="0" town="Town01"><waypoint x="100" y="-2"/><waypoint x="100" y="-2"/></route></routes>')
    add(Case("routes: identical waypoints", ["drive", "Town01", "--route", f"{same}:0"], ERROR, "same.xml"))
    add(Case("routes: for another town", ["drive", "Town02", "--route", f"{devtest}:0"], ERROR, "not Town02"))
    add(Case("routes: unknown id", ["drive", "Town01", "--route", f"{devtest}:99999"], ERROR, "99999"))
    add(Case("routes: unknown suite", ["eval", "--agent", "expert", "--routes", "lb9-nothing", "--out", str(s / "x")], ERROR))

    # -- scenes ---------------------------------------------------------------------------------
    scene_text = json.dumps({**scene, "vehicles": [{"x": 110.0, "y": 0.0, "yaw": 0.0, "length": 4.6, "width": 2.0}], "route": [[90.0, -2.0], [140.0, -2.0]]}).encode()
    for label, text in mutations(scene_text, rng, 15):
        path = write(s / "scenes" / f"{len(cases)}.json", text)
        add(Case(f"scene {label}", ["bev", "render", "--scene", path, "-o", str(s / "b.png")], EITHER))
    for label, body in [
        ("route 1e10 m", {**scene, "route": [[0, 0], [1e10, 1e10]]}),
        ("NaN ego", {**scene, "ego": {"x": float("nan"), "y": 0, "yaw": 0}}),
        ("negative length", {**scene, "vehicles": [{"x": 1, "y": 1, "yaw": 0, "length": -4, "width": 2}]}),
        ("unknown light", {**scene, "lights": {"999": "red"}}),
        ("unknown town", {**scene, "town": "Town99"}),
        ("10^5 vehicles", {**scene, "vehicles": [{"x": 100 + i * 1e-3, "y": 0, "yaw": 0, "length": 4, "width": 2} for i in range(100000)]}),
    ]:
        path = write(s / "scenes" / f"{len(cases)}.json", json.dumps(body))
        expect = EITHER if label in ("route 1e10 m", "10^5 vehicles") else ERROR
        add(Case(f"scene {label}", ["bev", "render", "--scene", path, "-o", str(s / "b.png")], expect))
    for flag, values in [("--scale", ["100000", "0", "-1"]), ("--size", ["100000", "0", "7"]), ("--meters-per-pixel", ["0", "-1", "nan", "inf", "1e-30"]), ("--channels", ["", "nothing", "road,road"])]:
        for v in values:
            add(Case(f"bev render {flag} {v}", ["bev", "render", "--scene", scene_file, "-o", str(s / "b.png"), flag, v], EITHER if (flag, v) in (("--size", "7"), ("--channels", "road,road")) else ERROR))
    add(Case("bev render -o into a missing directory", ["bev", "render", "--scene", scene_file, "-o", str(s / "no/such/dir/b.png")], EITHER))
    add(Case("bev render -o with an unknown extension", ["bev", "render", "--scene", scene_file, "-o", str(s / "b.bmp9")], EITHER))

    # -- map render / route plan arguments ------------------------------------------------------
    for flag, v in [("--max-side", "1000000"), ("--max-side", "0"), ("--px-per-m", "1000"), ("--px-per-m", "0"), ("--px-per-m", "nan"), ("--px-per-m", "-5"), ("--px-per-m", "inf")]:
        add(Case(f"map render {flag} {v}", ["map", "render", "Town01", "-o", str(s / "m.png"), flag, v], EITHER if (flag, v) == ("--px-per-m", "1000") else ERROR))
    add(Case("map render huge", ["map", "render", "Town01", "-o", str(s / "m.png"), "--max-side", "1000000", "--px-per-m", "1000"], ERROR, "--max-side"))
    for frm, to in [("nan,0", "1,1"), ("1e300,1e300", "0,0"), ("0", "1,1"), ("a,b", "1,1"), ("100,-2,inf", "300,-2"), ("100,-2", "100,-2")]:
        add(Case(f"route plan {frm} -> {to}", ["route", "plan", "Town01", "--from", frm, "--to", to], EITHER if frm == "100,-2" else ERROR))

    # -- cost eval ------------------------------------------------------------------------------
    def cost_case(label: str, body, expect=ERROR, needle=None, timeout=10.0):
        text = body if isinstance(body, (bytes, str)) else json.dumps(body)
        path = write(s / "cost" / f"{len(cases)}.json", text)
        add(Case(f"cost {label}", ["cost", "eval", "--input", path], expect, needle, timeout=timeout))

    for label, text in mutations(json.dumps(cost_request()).encode(), rng, 15):
        cost_case(label, text, EITHER)
    cost_case("target_weights 1e308", cost_request(target_weights={"location": 1e308, "yaw": 1e308}))
    cost_case("actions 1e300", cost_request(actions=[[1e300, 0]]))
    cost_case("actions NaN", '{"state":[0,0,0,3],"actions":[[NaN,0]],"target":[6,1],"weights":[1],"bev":[[[1]]]}')
    cost_case("BEV value 2", cost_request(bev=[[[2, 0]]], weights=[1]))
    cost_case("BEV value 300", cost_request(bev=[[[300]]], weights=[1]), needle="bev[0][0][0] is 300")
    cost_case("2-D BEV", cost_request(bev=[[0, 1]], weights=[1]))
    cost_case("ragged BEV", cost_request(bev=[[[0, 1], [1]]], weights=[1]))
    cost_case("weights shorter than channels", cost_request(weights=[1.0]))
    cost_case("T = 100,000", cost_request(actions=[[0.1, 0.0]] * 100000), needle="10000")
    cost_case("T = 10,000", cost_request(actions=[[0.1, 0.0]] * 10000), EITHER, timeout=20)
    cost_case("empty actions", cost_request(actions=[]))
    cost_case("state of 3", cost_request(state=[0, 0, 0]))
    cost_case("meters_per_pixel 0", cost_request(meters_per_pixel=0))
    cost_case("not an object", "[1, 2, 3]")
    for label, data in [
        ("npy shape (12, 1e5, 1e5)", npy_bytes((12, 100000, 100000))),
        ("npy shape (1e6, 1e6, 1e6)", npy_bytes((1000000, 1000000, 1000000))),
        ("npy shape overflows", npy_bytes((2**62, 2**62, 4))),
        ("npy shape (12, 100010, 0)", npy_bytes((12, 100010, 0))),
        ("npy f8", npy_bytes((1, 1, 1), "<f8", b"\0" * 8)),
        ("npy fortran", npy_bytes((1, 1, 1), "|u1", b"\1", fortran=True)),
        ("npy 2-D", npy_bytes((2, 2), "|u1", b"\0\1\0\1")),
        ("npy value 7", npy_bytes((1, 1, 1), "|u1", b"\7")),
        ("npy truncated header", npy_bytes((1, 1, 1), "|u1", b"\1")[:20]),
        ("npy header length 65535", b"\x93NUMPY\x01\x00\xff\xff" + b" " * 100),
        ("npy v2 header length 2^32-1", b"\x93NUMPY\x02\x00\xff\xff\xff\xff" + b" " * 100),
        ("npy not npy", b"hello"),
    ]:
        npy = write(s / "npy" / f"{len(cases)}.npy", data)
        body = cost_request(bev=npy, weights=[1.0] * 12)
        cost_case(label, body)
    cost_case("npy missing", cost_request(bev=str(s / "no.npy")))

    # -- eval arguments and result files --------------------------------------------------------
    base = ["eval", "--agent", "expert", "--routes", "random-Town01-1", "--traffic", "empty"]
    for flag, v, needle in [("--seeds", "0..100000000", "at most 10000"), ("--seeds", "5..2", None), ("--seeds", "a..b", None), ("--seeds", "-1", None), ("--jobs", "100000", "at most 1024"), ("--shard", "3/2", None), ("--shard", "0/0", None), ("--shard", "x", None)]:
        add(Case(f"eval {flag} {v}", base + ["--out", str(s / "e"), flag, v], ERROR, needle))
    for suite in ["random-Town01-100000", "random-Town99-1", "random-Town01-0", "random-Town01--1"]:
        add(Case(f"eval --routes {suite}", ["eval", "--agent", "expert", "--routes", suite, "--out", str(s / "e")], ERROR))
    add(Case("eval unknown agent", ["eval", "--agent", "nobody", "--routes", "random-Town01-1", "--out", str(s / "e")], ERROR, "nobody"))
    add(Case("drive unknown agent", ["drive", "Town01", "--agent", "nobody"], ERROR, "nobody"))

    # A real result, then tampered copies of it.
    real = s / "results"
    subprocess.run([binary, "eval", "--agent", "expert", "--routes", "random-Town01-1", "--traffic", "empty", "--out", str(real)], check=True, capture_output=True)
    result_files = sorted(real.glob("runs/**/*.json"))
    assert result_files, "the seed eval wrote no result"
    original = json.loads(result_files[0].read_text())

    def tampered(label: str, change: Callable[[dict], object], needle: Optional[str] = None):
        """A copy of the real run with its result changed: `eval merge` must refuse it, and a
        re-run of `eval` must not count it as done (it stops, naming the file to delete)."""
        for what in ("merge", "eval"):
            out = s / "tampered" / f"{len(cases)}-{what}"
            shutil.copytree(real, out)
            target = sorted(out.glob("runs/**/*.json"))[0]
            changed = change(json.loads(json.dumps(original)))
            target.write_text(changed if isinstance(changed, str) else json.dumps(changed))
            if what == "merge":
                add(Case(f"result {label}: eval merge", ["eval", "merge", str(out)], ERROR, needle))
                continue

            add(Case(f"result {label}: eval does not count it as done", ["eval", "--agent", "expert", "--routes", "random-Town01-1", "--traffic", "empty", "--out", str(out)], ERROR, "not a valid result file"))

    def set_key(key, value):
        def change(d):
            d[key] = value
            return d

        return change

    for key, value in [("driving_score", 250), ("route_completion", -5), ("infraction_penalty", 2), ("agent", "mpc"), ("seed", 99), ("route_id", "other")]:
        assert key in original, key
        tampered(f"{key} = {value}", set_key(key, value), key if key in ("driving_score", "route_completion", "infraction_penalty") else "belongs at")
    tampered("not JSON", lambda d: "{not json")
    (s / "empty-dir").mkdir(exist_ok=True)
    add(Case("eval merge of an empty directory", ["eval", "merge", str(s / "empty-dir")], ERROR))

    # -- output files: FIFO, symlink, device, stale temporaries ---------------------------------
    fifo = s / "special" / "f.png"
    fifo.parent.mkdir(parents=True, exist_ok=True)
    link_target = s / "special" / "real.png"
    link = s / "special" / "link.png"
    link_target.write_bytes(b"old")
    link.symlink_to(link_target)
    add(Case("map render through a symlink", ["map", "render", "Town01", "--max-side", "64", "-o", str(link)], OK,
             check=lambda: None if link.is_symlink() and link_target.read_bytes().startswith(b"\x89PNG") else "the symlink was replaced"))
    add(Case("map render to a directory", ["map", "render", "Town01", "--max-side", "64", "-o", str(s / "special")], ERROR))
    stale = s / "special" / ".m.png.tmp.4194305.0"
    stale.write_bytes(b"stale")
    add(Case("map render removes a dead run's temporary", ["map", "render", "Town01", "--max-side", "64", "-o", str(s / "special" / "m.png")], OK,
             check=lambda: "the stale temporary is still there" if stale.exists() else None))
    add(Case("bev render -o /dev/null", ["bev", "render", "--scene", scene_file, "-o", "/dev/null"], EITHER,
             check=lambda: None if Path("/dev/null").is_char_device() else "/dev/null was replaced"))

    # -- datasets, configs and models -----------------------------------------------------------
    ego = s / "ego-data"
    subprocess.run([binary, "collect", "ego", "--episodes", "6", "--max-steps", "40", "--traffic", "empty", "--out", str(ego)], check=True, capture_output=True)
    episodes = sorted(ego.glob("*.npz")) or sorted(ego.glob("**/*.npz"))
    assert episodes, "collect ego wrote no episode"

    def ego_variant(label: str, mutate: Callable[[Path], None], needle: Optional[str] = None):
        d = s / "ego-variants" / str(len(cases))
        shutil.copytree(ego, d)
        mutate(d)
        add(Case(f"ego data {label}: eval-ego", ["eval-ego", "--data", str(d)], ERROR, needle))
        add(Case(f"ego data {label}: train ego", ["train", "ego", "--data", str(d), "--out", str(d / "out")], ERROR, needle))

    first = episodes[0].relative_to(ego)

    def huge_member(d: Path, name="states", shape=(1000000, 1000000)):
        with zipfile.ZipFile(d / first, "w") as z:
            z.writestr(f"{name}.npy", npy_bytes(shape, "<f8", b"\0" * 64))

    ego_variant("npz header (1e6, 1e6)", huge_member, "npz array `states`")
    ego_variant("npz header overflows", lambda d: huge_member(d, shape=(2**40, 2**40)), "npz array `states`")
    for cut in (0, 10, 100, 1000):
        ego_variant(f"npz truncated at {cut}", lambda d, cut=cut: (d / first).write_bytes((ego / first).read_bytes()[:cut]), first.name)
    ego_variant("npz random bytes", lambda d: (d / first).write_bytes(bytes(rng.randrange(256) for _ in range(2000))), first.name)
    ego_variant("npz missing", lambda d: (d / first).unlink(), first.name)
    ego_variant("manifest missing", lambda d: (d / "manifest.json").unlink(), "manifest.json")
    ego_variant("manifest not JSON", lambda d: (d / "manifest.json").write_text("{"), "manifest.json")
    ego_variant("manifest empty", lambda d: (d / "manifest.json").write_text(""), "manifest.json")
    ego_variant("actions NaN", lambda d: _rewrite_npz(d / first, "actions", float("nan")), "actions")
    ego_variant("actions 5", lambda d: _rewrite_npz(d / first, "actions", 5.0), "actions")

    def train_config(kind: str, label: str, text: str, needle: Optional[str] = None, data: Optional[Path] = None):
        cfg = write(s / "configs" / f"{len(cases)}.toml", text)
        add(Case(f"train {kind} config {label}", ["train", kind, "--data", str(data or ego), "--out", str(s / "train-out" / str(len(cases))), "--config", cfg], ERROR, needle))

    for label, text, needle in [
        ("batch 100000", "batch_size = 100000\n", "batch_size"),
        ("epochs 0", "epochs = 0\n", None),
        ("learning_rate nan", "learning_rate = nan\n", "learning_rate"),
        ("horizon 1e6", "horizon = 1000000\n", "horizon"),
        ("unknown field", "colour = 3\n", "colour"),
        ("not TOML", "[[[\n", None),
        ("negative epochs", "epochs = -1\n", None),
        ("init NaN", "[init]\nwheelbase = nan\n", None),
    ]:
        train_config("ego", label, text, needle)
    add(Case("train ego --config missing", ["train", "ego", "--data", str(ego), "--out", str(s / "t"), "--config", str(s / "no.toml")], ERROR, "no.toml"))
    add(Case("train ego --device nothing", ["train", "ego", "--data", str(ego), "--out", str(s / "t"), "--device", "nothing"], ERROR))

    world = s / "world-data"
    subprocess.run([binary, "collect", "world", "--episodes", "6", "--steps", "200", "--straight-keep", "0", "--towns", "Town01", "--traffic", "empty", "--out", str(world)], check=True, capture_output=True)
    for label, text, needle in [
        ("batch 100000", "batch_size = 100000\n", "batch_size"),
        ("width 100000", "width = 100000\n", "width"),
        ("batch x width x context beyond memory", "batch_size = 4096\nwidth = 256\ncontext = 128\nhorizon = 128\n", None),
        ("case nothing", 'case = "nothing"\n', None),
        ("pos_weight unknown channel", "[pos_weight]\nunicorns = 2.0\n", "unicorns"),
        ("transport 4", "persistence_logit = 2.0\ntransport = 4\n", "transport"),
        ("init missing", 'init = "/no/such/model"\n', None),
    ]:
        train_config("world", label, text, needle, world)
    for label, text, needle in [
        ("batch 1e6", "batch_size = 1000000\n", "batch_size"),
        ("hidden 1e7", "hidden = 10000000\n", "hidden"),
        ("hidden 16384 x layers 64", "hidden = 16384\nlayers = 64\n", "needs at least"),
        ("world_model nonexistent", 'world_model = "nonexistent-model"\n', "world_model"),
        ("loss nothing", 'loss = "nothing"\n', None),
        ("cost_scale 0", "cost_scale = 0\n", "cost_scale"),
    ]:
        train_config("policy", label, text, needle, world)

    # A training run killed by SIGKILL at a random moment resumes to the end, leaving no temporary.
    killed = s / "killed-train"
    kill_cfg = write(s / "configs/kill.toml", "width = 4\nlatent = 2\ncontext = 2\nhorizon = 2\nbatch_size = 2\nsteps = 120\nval_every = 10\nval_windows = 2\n")
    train = [binary, "train", "world", "--data", str(world), "--out", str(killed), "--config", kill_cfg]
    victim = subprocess.Popen(train, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(rng.uniform(1.0, 3.0))
    victim.kill()
    victim.wait()

    def resumed_cleanly() -> Optional[str]:
        left = [str(p) for p in killed.rglob("*") if ".tmp." in p.name]
        if left:
            return f"temporaries left: {left}"
        return None if (killed / "world.json").exists() else "no world.json after the resumed run"

    add(Case("train world killed by SIGKILL, resumed", train[1:] + ["--resume"], OK, check=resumed_cleanly, timeout=120))

    world_eps = sorted(world.glob("**/*.npz"))
    world_first = world_eps[0].relative_to(world)

    def world_variant(label: str, mutate: Callable[[Path], None], needle: Optional[str] = None, extra=()):
        d = s / "world-variants" / str(len(cases))
        shutil.copytree(world, d)
        mutate(d)
        add(Case(f"world data {label}: eval-world", ["eval-world", "--data", str(d), "--model", str(REPO / "assets/models/world/simple-n20-cv"), *extra], ERROR, needle))

    world_variant("npz header (1e6, 1e6, 1e6)", lambda d: _replace_member(d / world_first, "frames", npy_bytes((1000000, 1000000, 1000000), "|u1", b"\0" * 64)), "npz array `frames`")
    world_variant("npz truncated", lambda d: (d / world_first).write_bytes((world / world_first).read_bytes()[:500]), world_first.name)
    world_variant("manifest missing", lambda d: (d / "manifest.json").unlink(), "manifest.json")
    world_variant("no test split", lambda d: _set_splits(d, "train"), "test")
    world_variant("channel table 99", lambda d: _set_manifest(d, "channel_table", 99), "channel table")
    add(Case("eval-world --max-windows 0", ["eval-world", "--data", str(world), "--max-windows", "0", "--model", str(REPO / "assets/models/world/simple-n20-cv")], ERROR, "max-windows"))
    add(Case("eval-world --horizon 0", ["eval-world", "--data", str(world), "--horizon", "0", "--model", str(REPO / "assets/models/world/simple-n20-cv")], ERROR))
    add(Case("eval-world --horizon 1000000", ["eval-world", "--data", str(world), "--horizon", "1000000", "--model", str(REPO / "assets/models/world/simple-n20-cv")], ERROR))
    # The cost-weight learner and its scorer need the planner agents' 192 px frames.
    add(Case("train weights on 64 px frames", ["train", "weights", "--data", str(world), "--out", str(s / "weights-out")], ERROR, "--size 192"))
    add(Case("eval-weights on 64 px frames", ["eval-weights", "--data", str(world)], ERROR, "--size 192"))
    add(Case("eval-weights --weights missing", ["eval-weights", "--data", str(world), "--weights", str(s / "no-weights")], ERROR, "weights.json"))
    add(Case("eval-weights --every 0", ["eval-weights", "--data", str(world), "--every", "0"], ERROR, "every"))
    add(Case("eval-world --split nothing", ["eval-world", "--data", str(world), "--split", "nothing", "--model", str(REPO / "assets/models/world/simple-n20-cv")], ERROR))

    def model_variant(label: str, mutate: Callable[[Path], None], needle: Optional[str] = None):
        d = s / "models" / str(len(cases))
        shutil.copytree(REPO / "assets/models/world/simple-n20-cv", d)
        mutate(d)
        add(Case(f"world model {label}", ["eval-world", "--data", str(world), "--model", str(d), "--max-windows", "4"], ERROR, needle))

    model_variant("width 1e7", lambda d: _set_json(d / "world.json", ("model", "width"), 10000000), "width")
    model_variant("size 1024 x width 256 x context 128", lambda d: [_set_json(d / "world.json", ("model", k), v) for k, v in (("size", 1024), ("width", 256), ("context", 128))], None)
    model_variant("weights missing", lambda d: (d / "world.safetensors").unlink(), "world.safetensors")
    model_variant("weights truncated", lambda d: (d / "world.safetensors").write_bytes((d / "world.safetensors").read_bytes()[:100]), "world.safetensors")
    model_variant("weights NaN (checksum matching)", _nan_weights, None)
    model_variant("world.json not JSON", lambda d: (d / "world.json").write_text("{"), "world.json")
    model_variant("checksum wrong", lambda d: _set_json(d / "world.json", ("weights_fnv1a",), "0"), None)

    ego_models = REPO / "assets/models/ego"
    for label, mutate in [("not JSON", lambda p: p.write_text("{")), ("wheelbase NaN", lambda p: p.write_text(p.read_text().replace('"wheelbase"', '"wheelbase_x"')))]:
        d = s / "ego-models" / str(len(cases))
        shutil.copytree(ego_models, d)
        mutate(d / "ego.json")
        add(Case(f"ego model {label}", ["eval-ego", "--data", str(ego), "--model", str(d / "ego.json")], ERROR, "ego.json"))

    # -- CLI arguments --------------------------------------------------------------------------
    for args in [
        ["drive", "Town01", "--seed", "99999999999999999999999"],
        ["drive", "Town01", "--seed", "-1"],
        ["drive", "Town01", "--traffic", "jammed"],
        ["drive", "Town99"],
        ["drive", "Town01", "--scenario", str(s / "no.json")],
        ["drive", "Town01", "--scenario", cost_file],
        ["collect", "ego", "--episodes", "0", "--out", str(s / "c")],
        ["collect", "ego", "--episodes", "100000000", "--out", str(s / "c")],
        ["collect", "ego", "--max-steps", "0", "--out", str(s / "c")],
        ["collect", "ego", "--hold-min", "10", "--hold-max", "2", "--out", str(s / "c")],
        ["collect", "world", "--size", "100000", "--out", str(s / "c")],
        ["collect", "world", "--size", "0", "--out", str(s / "c")],
        ["collect", "world", "--towns", "", "--out", str(s / "c")],
        ["collect", "world", "--threads", "100000", "--episodes", "2", "--out", str(s / "c")],
        ["collect", "world", "--steps", "1000000000", "--episodes", "100000000", "--out", str(s / "c")],
        ["eval-ego", "--data", str(ego), "--horizon", "0"],
        ["eval-ego", "--data", str(ego), "--horizon", "1000000"],
        ["eval-ego", "--data", str(ego), "--expert-episodes", "100000000"],
        ["eval-ego", "--data", str(s / "nothing")],
        ["bench", "nothing"],
        ["map", "info"],
        ["map", "info", "Town01", "--colour"],
        ["nothing"],
        ["cost", "eval", "--input", str(s)],
        ["cost", "eval", "--input", "/dev/zero"],
    ]:
        add(Case("args " + " ".join(a if len(a) < 40 else "…" for a in args), args, ERROR))
    return cases


# ---- npz helpers --------------------------------------------------------------------------------


def _rewrite_npz(path: Path, name: str, first_value: float) -> None:
    """Sets the first element of the `<f8` array `name` in the archive at `path`."""
    members = {}
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            members[info.filename] = z.read(info.filename)
    data = bytearray(members[f"{name}.npy"])
    assert data[:6] == b"\x93NUMPY" and b"'<f8'" in data[:200], "expected a little-endian f64 array"
    start = 10 + struct.unpack("<H", data[8:10])[0]
    data[start : start + 8] = struct.pack("<d", first_value)
    members[f"{name}.npy"] = bytes(data)
    with zipfile.ZipFile(path, "w") as z:
        for k, v in members.items():
            z.writestr(k, v)


def _replace_member(path: Path, name: str, data: bytes) -> None:
    members = {}
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            members[info.filename] = z.read(info.filename)
    members[f"{name}.npy"] = data
    with zipfile.ZipFile(path, "w") as z:
        for k, v in members.items():
            z.writestr(k, v)


def _set_json(path: Path, keys: tuple, value) -> None:
    doc = json.loads(path.read_text())
    node = doc
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    path.write_text(json.dumps(doc))


def _set_manifest(d: Path, key: str, value) -> None:
    _set_json(d / "manifest.json", (key,), value)


def _set_splits(d: Path, split: str) -> None:
    doc = json.loads((d / "manifest.json").read_text())
    for entry in doc.get("episodes", []):
        if "split" in entry:
            entry["split"] = split
    (d / "manifest.json").write_text(json.dumps(doc))


def _nan_weights(d: Path) -> None:
    """NaN in the first float of the weights, with the checksum recomputed to match."""
    path = d / "world.safetensors"
    data = bytearray(path.read_bytes())
    header_len = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8 : 8 + header_len])
    name, info = next((k, v) for k, v in header.items() if k != "__metadata__" and v["dtype"] == "F32")
    start = 8 + header_len + info["data_offsets"][0]
    data[start : start + 4] = struct.pack("<f", float("nan"))
    path.write_bytes(bytes(data))
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    doc = json.loads((d / "world.json").read_text())
    old = doc.get("weights_fnv1a")
    doc["weights_fnv1a"] = f"{h:016x}" if isinstance(old, str) else h
    (d / "world.json").write_text(json.dumps(doc))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tarmac", default=str(REPO / "target/release/tarmac"), help="the binary under test")
    parser.add_argument("--memory-gb", type=float, default=4.0, help="RLIMIT_AS of every case (GB)")
    parser.add_argument("--seed", type=int, default=18, help="seed of the mutations")
    parser.add_argument("--keep", action="store_true", help="keep the scratch directory")
    parser.add_argument("--only", default="", help="run only cases whose name contains this")
    parser.add_argument("-v", "--verbose", action="store_true", help="print every case")
    args = parser.parse_args()
    binary = str(Path(args.tarmac).resolve())
    scratch = Path(tempfile.mkdtemp(prefix="tarmac-battery-"))
    try:
        cases = [c for c in build_cases(scratch, binary, args.seed) if args.only in c.name]
        memory = int(args.memory_gb * 1e9)
        counts: dict[str, int] = {}
        slowest = (0.0, "")
        for case in cases:
            outcome = run_case(binary, case, memory, scratch)
            counts[outcome.verdict] = counts.get(outcome.verdict, 0) + 1
            slowest = max(slowest, (outcome.seconds, case.name))
            if outcome.verdict != "ok" or args.verbose:
                print(f"{outcome.verdict:8} {outcome.seconds:6.2f} s  {case.name}: {outcome.detail}", flush=True)
        summary = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        print(f"{len(cases)} cases under RLIMIT_AS {args.memory_gb:g} GB: {summary}; slowest {slowest[0]:.2f} s ({slowest[1]})")
        return 0 if set(counts) <= {"ok"} else 1
    finally:
        if args.keep:
            print(f"scratch kept: {scratch}")
        else:
            shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
