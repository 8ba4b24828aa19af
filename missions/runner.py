"""Launch one run: the SITL and the companion as two processes on loopback UDP.

The shell of the missions package: processes, ports, files and the wall clock live here.
Both processes are stopped by their PIDs in a ``finally``; each run gets its own free
UDP ports so that runs never meet one another.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from missionfile import load
from missions.scenario import load_scenario


@dataclass(frozen=True, slots=True)
class RunOptions:
    mission: Path
    out: Path
    seed: int | None = None
    realtime: bool = False
    wall_timeout_s: float | None = None  # default: generous, from the mission's duration
    progress: bool = True
    controller: str | None = None  # override [companion] controller
    camera: bool = True  # False: the SITL runs without its camera (the companion flies on GPS only)
    platform_link: bool = False  # True: the platform system on its own port (as behind a router)


@dataclass(frozen=True, slots=True)
class RunResult:
    out: Path
    sitl_rc: int | None
    companion_rc: int | None
    wall_s: float
    sim_s: float


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct UDP ports that are free on 127.0.0.1 right now."""
    socks, ports = [], []
    try:
        while len(ports) < n:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
            ports.append(s.getsockname()[1])
    finally:
        for s in socks:
            s.close()
    return ports


def _stop(proc: subprocess.Popen | None, grace_s: float = 5.0) -> int | None:
    """Stop a child by its PID: SIGTERM, then SIGKILL after ``grace_s``."""
    if proc is None:
        return None
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=grace_s)
    return proc.returncode


def _last_truth_row(path: Path) -> dict[str, str] | None:
    """The last complete row of truth.csv (cheap: reads the file's tail)."""
    try:
        with open(path, "rb") as f:
            header = f.readline().decode().strip().split(",")
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 4096))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines[:-1] if len(lines) > 1 else lines):
        cells = line.split(",")
        if len(cells) == len(header):
            return dict(zip(header, cells))
    return None


class CrashWatch:
    """Follows events.jsonl as the SITL appends to it; reads each new line once."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._offset = 0

    def crashed(self) -> bool:
        try:
            with open(self.path, "rb") as f:
                f.seek(self._offset)
                chunk = f.read()
        except OSError:
            return False
        complete = chunk[: chunk.rfind(b"\n") + 1]  # a half-written last line waits for the next look
        self._offset += len(complete)
        for line in complete.splitlines():
            with contextlib.suppress(ValueError):
                if json.loads(line).get("kind") == "CRASH":
                    return True
        return False


def validate_mission(path: Path) -> None:
    """Bind every package's tables of the mission now, so a bad key is named before anything starts."""
    from companion.core import load_companion_config
    from sitl.autopilot_config import load_shell
    from sitl.camera_config import load_camera_config
    from sitl.config import load_physics

    mission = load(path)
    load_physics(mission)
    load_shell(mission)
    load_camera_config(mission)
    load_companion_config(mission)


def run(opts: RunOptions) -> RunResult:
    """Fly one mission and leave its files in ``opts.out``; scoring is the caller's."""
    scenario = load_scenario(opts.mission)
    validate_mission(opts.mission)
    out = opts.out
    out.mkdir(parents=True, exist_ok=True)
    mission_copy = out / "mission.toml"
    shutil.copyfile(opts.mission, mission_copy)
    off_port, gcs_port, sitl_off_port, sitl_gcs_port, platform_port = free_udp_ports(5)
    seed = scenario.seed if opts.seed is None else opts.seed
    duration_s = scenario.duration_s
    wall_timeout = opts.wall_timeout_s or (duration_s * 4.0 + 60.0)
    py = sys.executable
    sitl_cmd = [
        py, "-m", "sitl", str(mission_copy), "--out", str(out), "--seed", str(seed),
        "--offboard-port", str(off_port), "--gcs-port", str(gcs_port),
        "--bind-offboard-port", str(sitl_off_port), "--bind-gcs-port", str(sitl_gcs_port),
        "--duration", str(duration_s),
    ]  # fmt: skip
    if not opts.realtime:
        sitl_cmd.append("--lockstep")
    if not opts.camera:
        sitl_cmd.append("--no-camera")
    if opts.platform_link:
        sitl_cmd += ["--platform-port", str(platform_port)]
    comp_cmd = [
        py, "-m", "companion", "--connect", f"udpin:127.0.0.1:{off_port}", "--mission", str(mission_copy),
        "--log", str(out / "flight.tlog"), "--diag", str(out / "controller.csv"),
    ]  # fmt: skip
    if opts.controller:
        comp_cmd += ["--controller", opts.controller]
    if opts.platform_link:
        comp_cmd += ["--platform", f"udpin:127.0.0.1:{platform_port}"]
    sitl = comp = None
    t0 = time.monotonic()
    sim_s = 0.0
    with open(out / "sitl.log", "wb") as sitl_log, open(out / "companion.log", "wb") as comp_log:
        try:
            comp = subprocess.Popen(comp_cmd, stdout=comp_log, stderr=subprocess.STDOUT)
            sitl = subprocess.Popen(sitl_cmd, stdout=sitl_log, stderr=subprocess.STDOUT)
            last_print = 0.0
            crash_watch = CrashWatch(out / "events.jsonl")
            while True:
                time.sleep(0.05)
                now = time.monotonic()
                row = _last_truth_row(out / "truth.csv")
                if row is not None:
                    sim_s = float(row.get("t_s", 0.0))
                if comp.poll() is not None or sitl.poll() is not None:
                    break
                if sim_s >= duration_s:
                    break
                if crash_watch.crashed():
                    time.sleep(0.5)
                    break
                if now - t0 > wall_timeout:
                    print(
                        f"[missions] wall-clock limit {wall_timeout:.0f} s reached; stopping", file=sys.stderr
                    )
                    break
                if opts.progress and now - last_print >= 1.0 and row is not None:
                    last_print = now
                    _progress(row, comp_log.name)
            # in real time, let the SITL write its last rows after the companion finished (in
            # lockstep it cannot advance without the companion: its logs are flushed on SIGTERM)
            if opts.realtime and comp.poll() is not None and sitl.poll() is None:
                time.sleep(0.3)
        finally:
            sitl_rc = _stop(sitl)
            comp_rc = _stop(comp)
    row = _last_truth_row(out / "truth.csv")
    if row is not None:
        sim_s = float(row.get("t_s", sim_s))
    return RunResult(out, sitl_rc, comp_rc, time.monotonic() - t0, sim_s)


def _progress(row: dict[str, str], companion_log: str) -> None:
    phase = "?"
    with contextlib.suppress(OSError):
        for line in reversed(Path(companion_log).read_text(errors="replace").splitlines()):
            if line.startswith("[companion] "):
                phase = line[len("[companion] ") :].split(":", 1)[0]
                break
    try:
        d = [float(row[f"p_{a}_m"]) - float(row[f"plat_p_{a}_m"]) for a in "ned"]
        dist = (d[0] ** 2 + d[1] ** 2 + d[2] ** 2) ** 0.5
    except (KeyError, ValueError):
        dist = float("nan")
    print(f"[missions] t = {float(row.get('t_s', 'nan')):6.2f} s  phase {phase:<10}  distance to the deck {dist:6.2f} m",
          file=sys.stderr, flush=True)  # fmt: skip
