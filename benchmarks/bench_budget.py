"""Benchmark: the paper mission's CPU, part by part, against issue 12's budget of 0.15 CPU-s per
simulated second (SITL + companion), and how much of each part the libraries alone cost.

    python benchmarks/bench_budget.py [--mission missions/paper.toml] [--reps 3] [--flights 3]

Flies the mission through the runner (lockstep, camera on, as bench_mission.py; the median CPU of
``--flights`` flights), then re-does each part of the flight's
work in this process, on the flight's own data, timed with this thread's CPU clock (median of
``--reps`` passes):

- **start-up**: a fresh interpreter importing what each process imports, and one importing only
  the third-party modules that process loads (numpy, OpenCV, pymavlink, ...), run by run;
- **companion, link**: pymavlink's ``MAVLink.decode`` of every frame the companion received
  (``flight.tlog``), unsigned; then with the signature guard (mavsign), whose floor is one
  SHA-256 per frame (hashlib);
- **companion, core**: ``CompanionCore.handle`` of the decoded messages by kind (the control
  tick on each ATTITUDE, the image chunks, the rest) and the vision work it defers
  (``background``: JPEG decode, ArUco detection, eq. (6)), whose floor is ``cv2.imdecode`` (grey,
  whole frame) of the same JPEGs, detection not counted;
- **SITL, camera**: ``sitl.camera.render`` and the JPEG encode of every exposure the flight's
  camera made (its truth.csv at the camera rate), whose floor is ``cv2.imencode``;
- **the rest**: the flight's measured CPU (rusage of both processes) minus the parts above: the
  SITL's tick (physics, autopilot, telemetry, framing and sending, receiving; the flights run
  with ``[sitl] perf_counters``, so the SITL's own timing of each phase of its ticks is printed
  under it), the companion's shell (sockets, tlog, controller log), and whatever two processes
  sharing two cores cost each other (caches, the camera thread's contention) that a part timed
  alone does not see.

The "library floor" column is what pymavlink, OpenCV, hashlib and the interpreter cost for the
mission's work with none of the project's code around them: the part of the budget no
restructuring of our Python can give back. The difference between the aim and the floor is
what all of our own code together may spend.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from bench_mission import CPU_AIM, PROCESS_IMPORTS, PROCESSES, child_cpu_s, fly_once  # noqa: E402
from bench_vision import flown_views  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from companion.core import OUR_COMPONENT, CompanionCore, load_companion_config  # noqa: E402
from companion.link import AnswerCache, handle_tick_once  # noqa: E402
from mavsign import SigningGuard  # noqa: E402
from missionfile import load as load_mission  # noqa: E402
from missions.runner import child_env  # noqa: E402
from sitl.camera import render  # noqa: E402
from sitl.imagestream import camera_participant, encode_jpeg  # noqa: E402

#: the project's own top-level packages (everything else a process loads is the libraries' or Python's)
OUR_PACKAGES = frozenset({"sitl", "companion", "missions", "missionfile", "mavsign"})
#: prints the third-party modules (dotted names) a statement leaves loaded
_LOADED = (
    "import sys, json; print(json.dumps(sorted(m for m in list(sys.modules) if m.split('.')[0] "
    "not in sys.stdlib_module_names and m.split('.')[0] not in {ours!r} and not m.startswith('_'))))"
)
clock = time.thread_time


@dataclass(frozen=True, slots=True)
class Part:
    process: str
    name: str
    cpu_s: float  # over the whole flight
    floor_s: float | None  # what the libraries alone cost for it (None: not separated)


def interleaved(reps: int, *passes: Callable[[], float]) -> list[float]:
    """The median of each pass over ``reps`` rounds, the passes taking turns in every round (so
    that a shared machine's drift falls on all of them alike, and their differences hold)."""
    rounds = [[f() for f in passes] for _ in range(reps)]
    return [statistics.median(r[i] for r in rounds) for i in range(len(passes))]


def tlog_frames(path: Path) -> list[bytes]:
    """Every frame of a tlog, in order (read by pymavlink's ``mavutil``; signatures not checked)."""
    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (m := log.recv_msg()) is not None:
        out.append(bytes(m.get_msgbuf()))
    return out


def with_perf_counters(mission: Path, tmp: Path) -> Path:
    """A copy of ``mission`` whose SITL times the phases of its ticks (``[sitl] perf_counters``:
    a few us a tick, the flight unchanged)."""
    text = mission.read_text()
    if "sitl" in tomllib.loads(text):
        text = re.sub(r"(?m)^\[sitl\][^\n]*$", lambda m: m.group(0) + "\nperf_counters = true", text, count=1)
    else:
        text += "\n[sitl]\nperf_counters = true\n"
    out = tmp / mission.name
    out.write_text(text)
    return out


def sitl_phases(folder: Path) -> dict[str, float]:
    """The SITL's main-thread CPU per phase of a tick, total s over the flight (its STOP event)."""
    stop = json.loads((folder / "events.jsonl").read_text().splitlines()[-1])
    per = stop.get("perf_us_per_tick", {})
    return {phase: us * 1e-6 * stop["perf_ticks"] for phase, us in per.items() if phase != "total"}


def flight_data(mission: Path, tmp: Path, flights: int) -> tuple[Path, float, dict[str, float]]:
    """(run folder of the last, simulated s, median CPU-s by process) of ``flights`` flights of
    ``mission`` (lockstep: the same flight each time), their children loading their bytecode
    from a cache that a first, uncounted flight filled (as deployed)."""
    pycache = tmp / "pycache"
    mission = with_perf_counters(mission.resolve(), tmp)
    fly_once(mission.resolve(), tmp / "warm", ROOT, camera=True, pycache=pycache)
    done = []
    for i in range(flights):
        out = tmp / f"flight-{i}"
        done.append(fly_once(mission.resolve(), out, ROOT, camera=True, pycache=pycache))
    if any(fl.outcome != "LANDED" for fl in done):
        print(
            f"bench_budget: outcomes {[fl.outcome for fl in done]}; parts measured all the same",
            file=sys.stderr,
        )
    cpu = {p: statistics.median(fl.cpu_s[p] for fl in done) for p in PROCESSES}
    return out, done[-1].sim_s, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper.toml")
    ap.add_argument("--reps", type=int, default=3, help="passes of each part (median)")
    ap.add_argument("--flights", type=int, default=3, help="flights whose CPU is measured (median)")
    args = ap.parse_args()
    cv2.setNumThreads(1)  # as both processes run OpenCV
    with tempfile.TemporaryDirectory() as d:
        folder, sim_s, measured = flight_data(args.mission, Path(d), args.flights)
        mission = load_mission(folder / "mission.toml")
        key_file = folder / "signing.key"
        key = bytes.fromhex(key_file.read_text().strip()) if key_file.exists() else None
        frames = tlog_frames(folder / "flight.tlog")
        received = [f for f in frames if (f[5], f[6]) != (1, OUR_COMPONENT)]
        env = child_env(os.environ, Path(d) / "pycache")
        parts = measure(args.reps, mission, folder, key, received, env)
        phases = sitl_phases(folder)
    report(parts, sim_s, measured, len(received), len(frames) - len(received), phases)
    return 0


def measure(
    reps: int, mission, folder: Path, key: bytes | None, received: list[bytes], env: dict[str, str] | None
) -> list[Part]:
    parts = []
    for p in PROCESSES:
        ours, libraries = imports_cpu_s(PROCESS_IMPORTS[p], reps, env)
        parts.append(Part(p, "start-up imports", ours, libraries))
    link, msgs = measure_link(reps, key, received)
    camera, jpegs = measure_camera(reps, mission, folder)
    return parts + link + measure_core(reps, mission, msgs, jpegs) + camera


def measure_link(reps: int, key: bytes | None, received: list[bytes]) -> tuple[list[Part], list]:
    """pymavlink's decode of the received frames, then with the signature guard."""

    def decode(signed: bool) -> tuple[float, list]:
        mav = mavlink.MAVLink(None)
        if signed and key is not None:
            SigningGuard(key, unix_time=lambda: 0.0).attach(mav, sign_outgoing=False)
        fs = [bytearray(f) for f in received]
        t0 = clock()
        msgs = [mav.decode(f) for f in fs]
        return clock() - t0, msgs

    if key is None:
        (plain,) = interleaved(reps, lambda: decode(False)[0])
        return [Part("companion", "pymavlink decode", plain, plain)], decode(False)[1]

    def sha() -> float:
        t0 = clock()
        for f in received:
            hashlib.sha256(key + f[:-6]).digest()
        return clock() - t0

    plain, guarded, floor = interleaved(reps, lambda: decode(False)[0], lambda: decode(True)[0], sha)
    return [
        Part("companion", "pymavlink decode", plain, plain),
        Part("companion", "signature checks", guarded - plain, floor),
    ], decode(True)[1]


def _kind(msg) -> str:
    kind = msg.get_type()
    if kind == "ATTITUDE":
        return "control ticks (ATTITUDE)"
    return "image chunks" if kind == "ENCAPSULATED_DATA" else "other messages"


def measure_core(reps: int, mission, msgs: list, jpegs: list[bytes]) -> list[Part]:
    """The companion's core on the decoded messages, by kind, and the vision it defers."""

    def core_pass() -> dict[str, float]:
        core = CompanionCore(load_companion_config(mission))
        cache = AnswerCache()
        acc = dict.fromkeys(("control ticks (ATTITUDE)", "image chunks", "other messages", "vision"), 0.0)
        for m in msgs:
            t0 = clock()
            handle_tick_once(core, cache, m)
            acc[_kind(m)] += clock() - t0
            if core.ticked:
                t0 = clock()
                core.background()
                acc["vision"] += clock() - t0
        return acc

    def decode_grey() -> float:
        t0 = clock()
        for j in jpegs:
            cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_GRAYSCALE)
        return clock() - t0

    passes, floors = [], []
    for _ in range(reps):
        passes.append(core_pass())
        floors.append(decode_grey())
    parts = [
        Part("companion", label, statistics.median(p[label] for p in passes), None)
        for label in ("control ticks (ATTITUDE)", "image chunks", "other messages")
    ]
    vision = statistics.median(p["vision"] for p in passes)
    return [*parts, Part("companion", "vision (decode, detect, (6))", vision, statistics.median(floors))]


def measure_camera(reps: int, mission, folder: Path) -> tuple[list[Part], list[bytes]]:
    """The SITL camera's render and encode of the flight's exposures; the JPEGs."""
    cam = camera_participant(mission)
    cfg = cam.cfg
    views = list(flown_views(folder / "truth.csv", cfg.rate_hz, cam.geometry))

    def draw(i: int, v) -> np.ndarray:
        return render(cam.scene, v.p_body_ned_m, v.q_wxyz, v.deck_top_ned_m, v.deck_yaw_rad, i)

    def camera_pass() -> tuple[float, float]:
        t_render = t_encode = 0.0
        for i, v in enumerate(views):
            t0 = clock()
            img = draw(i, v)
            t1 = clock()
            encode_jpeg(img, cfg.jpeg_quality, i, i)
            t_encode += clock() - t1
            t_render += t1 - t0
        return t_render, t_encode

    imgs = [draw(i, v) for i, v in enumerate(views)]
    params = [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality), cv2.IMWRITE_JPEG_OPTIMIZE, 1]

    def imencode() -> float:
        t0 = clock()
        for img in imgs:
            cv2.imencode(".jpg", img, params)
        return clock() - t0

    cams, floors = [], []
    for _ in range(reps):
        cams.append(camera_pass())
        floors.append(imencode())
    jpegs = [encode_jpeg(img, cfg.jpeg_quality, i, i) for i, img in enumerate(imgs)]
    return [
        Part("sitl", "camera render", statistics.median(c[0] for c in cams), None),
        Part("sitl", "camera JPEG encode", statistics.median(c[1] for c in cams), statistics.median(floors)),
    ], jpegs


def library_imports(statement: str, env: dict[str, str] | None) -> str:
    """An import statement for exactly the third-party modules ``statement`` loads."""
    probe = statement + "; " + _LOADED.format(ours=set(OUR_PACKAGES))
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, env=env, check=True, capture_output=True, text=True
    ).stdout
    names = json.loads(out.strip().splitlines()[-1])
    return "import " + ", ".join(names)  # (the first run also filled the bytecode cache)


def imports_cpu_s(statement: str, reps: int, env: dict[str, str] | None) -> tuple[float, float]:
    """Median CPU-s (user + system) of a fresh interpreter running ``statement``, and of one
    importing only the third-party modules it loads; interleaved run by run (a shared machine
    drifts), after a first run that fills the bytecode cache."""
    libraries = library_imports(statement, env)
    # as both processes' entry points set it before numpy loads (sitl/__main__.py, companion/__main__.py)
    lib_env = {**(env if env is not None else os.environ), "OPENBLAS_NUM_THREADS": "1"}
    ours, libs = [], []
    for _ in range(reps):
        ours.append(child_cpu_s(statement, ROOT, env))
        libs.append(child_cpu_s(libraries, ROOT, lib_env))
    return statistics.median(ours), statistics.median(libs)


def report(
    parts: list[Part],
    sim_s: float,
    measured: dict[str, float],
    n_in: int,
    n_out: int,
    phases: dict[str, float],
) -> None:
    def per(x: float) -> float:
        return x / sim_s

    print(
        f"the flight: {sim_s:.1f} sim-s; median CPU sitl {measured['sitl']:.2f} s, companion {measured['companion']:.2f} s "
        f"({per(sum(measured.values())):.3f} CPU-s per sim-s); the companion received {n_in} frames, sent {n_out}"
    )
    print(f"{'process':10s} {'part':34s} {'CPU-s/sim-s':>11s} {'library floor':>13s} {'% of aim':>8s}")
    floor_total = 0.0
    for p in PROCESSES:
        rest = measured[p]
        for part in (x for x in parts if x.process == p):
            rest -= part.cpu_s
            floor = part.floor_s if part.floor_s is not None else 0.0
            floor_total += floor
            fl = f"{per(part.floor_s):13.4f}" if part.floor_s is not None else f"{'-':>13s}"
            print(
                f"{p:10s} {part.name:34s} {per(part.cpu_s):11.4f} {fl} {100 * per(part.cpu_s) / CPU_AIM:7.1f}%"
            )
        print(
            f"{p:10s} {'the rest (measured - parts)':34s} {per(rest):11.4f} {'-':>13s} {100 * per(rest) / CPU_AIM:7.1f}%"
        )
        if p == "sitl" and phases:  # what the rest is: the tick, timed by the SITL itself
            for phase, cpu_s in phases.items():
                print(f"{'':10s} {'  tick: ' + phase:34s} {per(cpu_s):11.4f}")
    total = per(sum(measured.values()))
    floor = per(floor_total)
    room = CPU_AIM - floor
    print(
        f"both: measured {total:.3f} CPU-s per sim-s ({total / CPU_AIM:.2f}x the aim {CPU_AIM}); the parts' library "
        f"floor {floor:.3f} ({100 * floor / CPU_AIM:.0f}% of the aim); "
        + (
            f"left within the aim for all of our own code: {room:.3f}, against {total - floor:.3f} it uses now "
            f"({(total - floor) / room:.1f}x)"
            if room > 0
            else "the floor alone exceeds the aim"
        )
    )


if __name__ == "__main__":
    sys.exit(main())
