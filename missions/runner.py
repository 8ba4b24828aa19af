"""Launch one run: the SITL and the companion as two processes on loopback UDP.

The shell of the missions package: processes, ports, files and the wall clock live here.
Every process the runner starts (SITL, companion, a restarted companion, CPU hogs) is stopped
by its PID in a ``finally``; each run holds its own UDP port block (missions/ports.py) so that
parallel runs never meet.  The PIDs of the children are written to ``pids.json`` in the run
folder while they live, so a campaign can stop them by PID if the runner itself is killed.

Fault hooks (:class:`FaultHooks`, used by ``python -m missions faults``): busy-loop processes
beside the flight, a companion killed by PID when the feet fall below a height above the deck
(and optionally restarted), and a rogue sender that commands a disarm from a stranger's address.
"""

from __future__ import annotations

import contextlib
import enum
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from mavsign import write_key_file
from missionfile import load
from missions.ports import PortBlock, port_block
from missions.scenario import load_scenario


@dataclass(frozen=True, slots=True)
class FaultHooks:
    """What the runner does to a flight besides flying it (all off by default).

    ``kill_companion_below_m``: SIGKILL the companion by PID once the vehicle is in OFFBOARD and
    its feet are less than this high above the deck top.  ``restart_companion_after_s``: start a
    new companion this long (wall clock) after the kill.  ``observe_s``: without a
    restart, how much sim time to keep flying after the kill before the run ends.
    In real time, when the companion ends by itself while a hook is set, the SITL flies on for
    ``observe_s`` of sim time too (a disarmed vehicle falls; a failsafe hovers).
    ``rogue_disarm_at_s``: at this sim time a stranger (system 255) sends forced-disarm
    COMMAND_LONGs, unsigned, to the SITL's offboard port (``rogue_count`` of them, 20 ms apart).
    ``cpu_hogs``: that many busy-loop processes run beside the flight.
    """

    cpu_hogs: int = 0
    kill_companion_below_m: float | None = None
    restart_companion_after_s: float | None = None
    observe_s: float = 8.0
    rogue_disarm_at_s: float | None = None
    rogue_count: int = 20

    def __post_init__(self) -> None:
        if self.cpu_hogs < 0:
            raise ValueError(f"cpu_hogs must be >= 0 (got {self.cpu_hogs})")
        if self.restart_companion_after_s is not None and self.kill_companion_below_m is None:
            raise ValueError("restart_companion_after_s needs kill_companion_below_m")

    @property
    def active(self) -> bool:
        return (
            bool(self.cpu_hogs)
            or self.kill_companion_below_m is not None
            or self.rogue_disarm_at_s is not None
        )


class EndReason(enum.Enum):
    """Why the runner stopped the flight."""

    DURATION = "duration"  # the mission's sim duration was reached
    COMPANION_EXIT = "companion_exit"  # the companion's sequence ended
    SITL_EXIT = "sitl_exit"  # the SITL stopped by itself (e.g. its lockstep timeout)
    CRASH = "crash"  # a CRASH event
    OBSERVED = "observed"  # a fault hook's observation window after a kill ended
    WALL_TIMEOUT = "wall_timeout"  # the wall-clock limit: a hung flight
    STALLED = "stalled"  # sim time did not advance for stall_timeout_s of wall time: a hung flight
    STOPPED = "stopped"  # asked to stop (Ctrl-C of a campaign)


@dataclass(frozen=True, slots=True)
class RunOptions:
    mission: Path
    out: Path
    seed: int | None = None
    realtime: bool = False
    wall_timeout_s: float | None = (
        None  # default: 20 x the mission's duration + 120 s (a loaded machine is slow)
    )
    stall_timeout_s: float = 60.0  # wall time without the sim clock advancing before a flight counts as hung
    progress: bool = True
    controller: str | None = None  # override [companion] controller
    camera: bool = True  # False: the SITL runs without its camera (the companion flies on GPS only)
    ports: PortBlock | None = None  # None: the runner takes a free block for the run
    platform_link: bool = False  # True: the platform system on its own port (as behind a router)
    hooks: FaultHooks = field(default_factory=FaultHooks)
    signed: bool = True  # MAVLink 2 signing with a fresh key per run (False: the mission's own setting)
    bytecode_cache: Path | None = None  # the children write and read their bytecode here (see child_env)


@dataclass(frozen=True, slots=True)
class RunResult:
    out: Path
    sitl_rc: int | None
    companion_rc: int | None
    wall_s: float
    sim_s: float
    ended_by: EndReason = EndReason.DURATION
    cpu_s: float | None = None  # user + system CPU of the SITL and the companion(s)
    cpu_s_by_process: tuple[tuple[str, float], ...] = ()  # (child name, its user + system CPU s), reaped ones
    hook_events: tuple[dict, ...] = ()  # what the fault hooks did, with wall and sim times


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct UDP ports that are free on 127.0.0.1 right now (for tests of one process)."""
    socks: list[socket.socket] = []
    ports: list[int] = []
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


def child_env(environ: Mapping[str, str], bytecode_cache: Path | None) -> dict[str, str] | None:
    """The environment of a flight's children: the runner's own (None), or with a bytecode cache.

    Python compiles every module it imports whose bytecode it may not write
    (``PYTHONDONTWRITEBYTECODE``, as this project's machines set): about 0.07 CPU-s of the
    project's own modules per child start, twice a flight (docs/RESULTS.md, session 6). With a
    cache the children write their bytecode under ``bytecode_cache`` (``PYTHONPYCACHEPREFIX``,
    outside the source tree) and the next flight's children load it; Python checks each entry
    against its source's size and time, so an edited module is compiled again.
    """
    if bytecode_cache is None:
        return None
    env = {k: v for k, v in environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(bytecode_cache)
    return env


class Child:
    """A child process reaped with ``os.wait4`` so that its CPU time is known exactly."""

    def __init__(self, name: str, cmd: list[str], log, env: Mapping[str, str] | None = None) -> None:
        self.name = name
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
        self.cpu_s: float | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _reap(self, flags: int) -> bool:
        if self.proc.returncode is not None:
            return True
        try:
            pid, status, ru = os.wait4(self.proc.pid, flags)
        except ChildProcessError:
            self.proc.returncode = self.proc.returncode if self.proc.returncode is not None else -1
            return True
        if pid == 0:
            return False
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        self.cpu_s = ru.ru_utime + ru.ru_stime
        return True

    def exited(self) -> bool:
        return self._reap(os.WNOHANG)

    def stop(self, grace_s: float = 5.0, sig: int = signal.SIGTERM) -> int | None:
        """Stop by PID: ``sig`` (SIGTERM), then SIGKILL after ``grace_s``; returns the exit code."""
        if not self.exited():
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, sig)
            deadline = time.monotonic() + grace_s
            while not self.exited() and time.monotonic() < deadline:
                time.sleep(0.02)
            if not self.exited():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.proc.pid, signal.SIGKILL)
                self._reap(0)
        return self.proc.returncode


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


def feet_height_above_deck_m(row: dict[str, str], feet_below_cog_m: float) -> float | None:
    """Height of the vehicle's feet above the deck top (NED z grows downwards)."""
    try:
        return float(row["plat_p_d_m"]) - float(row["p_d_m"]) - feet_below_cog_m
    except (KeyError, ValueError):
        return None


def send_rogue_disarm(port: int, count: int, interval_s: float = 0.02) -> int:
    """A stranger (system 255, component 190) sends forced-disarm commands, unsigned, to ``port``."""
    from pymavlink.dialects.v20 import common as mavlink

    class _Sink:
        def write(self, _b: bytes) -> None:  # pymavlink wants a file; we send the bytes ourselves
            pass

    mav = mavlink.MAVLink(_Sink(), srcSystem=255, srcComponent=190)
    msg = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0
    )
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(count):
            s.sendto(msg.pack(mav), ("127.0.0.1", port))
            sent += 1
            time.sleep(interval_s)
    return sent


def _hog_cmd() -> list[str]:
    return [sys.executable, "-c", "while True: pass"]


def _write_pids(out: Path, children: list[Child]) -> None:
    live = {c.name: c.pid for c in children if c.proc.returncode is None}
    tmp = out / "pids.json.tmp"
    tmp.write_text(json.dumps(live))
    tmp.replace(out / "pids.json")


@contextlib.contextmanager
def _ports(opts: RunOptions) -> Iterator[PortBlock]:
    if opts.ports is not None:
        yield opts.ports
    else:
        with port_block() as block:
            yield block


def run(opts: RunOptions, stop_requested: Callable[[], bool] | None = None) -> RunResult:
    """Fly one mission and leave its files in ``opts.out``; scoring is the caller's.

    ``stop_requested`` is asked about once a second; when it answers True the flight is stopped
    (``EndReason.STOPPED``).
    """
    scenario = load_scenario(opts.mission)
    validate_mission(opts.mission)
    out = opts.out
    out.mkdir(parents=True, exist_ok=True)
    mission_copy = out / "mission.toml"
    if Path(opts.mission).resolve() != mission_copy.resolve():
        shutil.copyfile(opts.mission, mission_copy)
    with _ports(opts) as ports:
        return _fly(opts, scenario, mission_copy, ports, stop_requested)


def _fly(opts: RunOptions, scenario, mission_copy: Path, ports: PortBlock, stop_requested) -> RunResult:  # noqa: C901 (complexity 31: to be split, issue 13)
    from sitl.config import load_physics

    out = opts.out
    hooks = opts.hooks
    feet_m = load_physics(load(mission_copy)).vehicle.feet_below_cog_m
    seed = scenario.seed if opts.seed is None else opts.seed
    duration_s = scenario.duration_s
    wall_timeout = opts.wall_timeout_s or (duration_s * 20.0 + 120.0)
    py = sys.executable
    sitl_cmd = [
        py, "-m", "sitl", str(mission_copy), "--out", str(out), "--seed", str(seed),
        "--offboard-port", str(ports.offboard_port), "--gcs-port", str(ports.gcs_port),
        "--bind-offboard-port", str(ports.sitl_offboard_port), "--bind-gcs-port", str(ports.sitl_gcs_port),
        "--duration", str(duration_s),
    ]  # fmt: skip
    if not opts.realtime:
        sitl_cmd.append("--lockstep")
    if not opts.camera:
        sitl_cmd.append("--no-camera")
    signing: list[str] = []
    if opts.signed:  # a fresh key for this run only: frames of other runs fail their signature
        key_file = out / "signing.key"
        write_key_file(key_file, secrets.token_bytes(32))
        signing = ["--signing-key-file", str(key_file)]
        sitl_cmd += signing
    if opts.platform_link:
        sitl_cmd += ["--platform-port", str(ports.platform_port)]

    def comp_cmd(n: int) -> list[str]:
        tag = "" if n == 1 else f"-{n}"
        cmd = [
            py, "-m", "companion", "--connect", f"udpin:127.0.0.1:{ports.offboard_port}",
            "--mission", str(mission_copy),
            "--log", str(out / f"flight{tag}.tlog"), "--diag", str(out / f"controller{tag}.csv"),
        ]  # fmt: skip
        if opts.platform_link:
            cmd += ["--platform", f"udpin:127.0.0.1:{ports.platform_port}"]
        return cmd + (["--controller", opts.controller] if opts.controller else []) + signing

    children: list[Child] = []
    hook_events: list[dict] = []
    t0 = time.monotonic()
    sim_s = 0.0
    ended_by = EndReason.DURATION
    sitl = comp = None
    with open(out / "sitl.log", "wb") as sitl_log, open(out / "companion.log", "wb") as comp_log:
        try:
            for i in range(hooks.cpu_hogs):
                children.append(Child(f"cpu_hog_{i}", _hog_cmd(), subprocess.DEVNULL))
            env = child_env(os.environ, opts.bytecode_cache)
            comp = Child("companion", comp_cmd(1), comp_log, env)
            sitl = Child("sitl", sitl_cmd, sitl_log, env)
            children += [comp, sitl]
            _write_pids(out, children)
            last_print = last_stop_check = 0.0
            last_sim_s, last_advance = -1.0, t0
            crash_watch = CrashWatch(out / "events.jsonl")
            killed_at_sim = killed_at_wall = None
            restarts = 0
            rogue_sent = False
            while True:
                time.sleep(0.05)
                now = time.monotonic()
                row = _last_truth_row(out / "truth.csv")
                if row is not None:
                    sim_s = float(row.get("t_s", 0.0))
                if sim_s != last_sim_s:
                    last_sim_s, last_advance = sim_s, now
                if sitl.exited():
                    row = _last_truth_row(out / "truth.csv") or row
                    done = row is not None and float(row.get("t_s", 0.0)) >= duration_s - 0.05
                    ended_by = (
                        EndReason.DURATION if done and sitl.proc.returncode == 0 else EndReason.SITL_EXIT
                    )
                    break
                if killed_at_sim is None and comp.exited():
                    if not (opts.realtime and hooks.active and hooks.observe_s > 0):
                        ended_by = EndReason.COMPANION_EXIT
                        break
                    killed_at_sim = sim_s  # a hook's flight: watch what the vehicle does without it
                    hook_events.append({"hook": "companion_ended", "t_s": sim_s, "rc": comp.proc.returncode})
                if sim_s >= duration_s:
                    break
                if crash_watch.crashed():
                    ended_by = EndReason.CRASH
                    time.sleep(0.5)
                    break
                if sim_s > 0.0 and now - last_advance > opts.stall_timeout_s:  # start-up: the wall limit
                    print(f"[missions] sim time stuck at {sim_s:.2f} s for {opts.stall_timeout_s:.0f} s; stopping",
                          file=sys.stderr)  # fmt: skip
                    ended_by = EndReason.STALLED
                    break
                if now - t0 > wall_timeout:
                    print(
                        f"[missions] wall-clock limit {wall_timeout:.0f} s reached; stopping", file=sys.stderr
                    )
                    ended_by = EndReason.WALL_TIMEOUT
                    break
                if stop_requested is not None and now - last_stop_check >= 1.0:
                    last_stop_check = now
                    if stop_requested():
                        ended_by = EndReason.STOPPED
                        break
                # ---- fault hooks
                if (
                    hooks.kill_companion_below_m is not None
                    and killed_at_sim is None
                    and row is not None
                    and row.get("mode") == "OFFBOARD"
                ):
                    h = feet_height_above_deck_m(row, feet_m)
                    if h is not None and h < hooks.kill_companion_below_m:
                        comp.stop(grace_s=1.0, sig=signal.SIGKILL)
                        killed_at_sim, killed_at_wall = sim_s, now
                        hook_events.append({"hook": "companion_killed", "t_s": sim_s, "feet_above_deck_m": h,
                                            "pid": comp.pid})  # fmt: skip
                        _write_pids(out, children)
                if (
                    killed_at_wall is not None
                    and hooks.restart_companion_after_s is not None
                    and restarts == 0
                    and now - killed_at_wall >= hooks.restart_companion_after_s
                ):
                    restarts = 1
                    comp = Child("companion_2", comp_cmd(2), comp_log, env)
                    children.append(comp)
                    hook_events.append({"hook": "companion_restarted", "t_s": sim_s, "pid": comp.pid})
                    _write_pids(out, children)
                if restarts and comp.exited():
                    ended_by = EndReason.COMPANION_EXIT
                    break
                if (
                    killed_at_sim is not None
                    and hooks.restart_companion_after_s is None
                    and sim_s - killed_at_sim >= hooks.observe_s
                ):
                    ended_by = EndReason.OBSERVED
                    break
                if (
                    hooks.rogue_disarm_at_s is not None
                    and not rogue_sent
                    and sim_s >= hooks.rogue_disarm_at_s
                ):
                    rogue_sent = True
                    n = send_rogue_disarm(ports.sitl_offboard_port, hooks.rogue_count)
                    hook_events.append({"hook": "rogue_disarm_sent", "t_s": sim_s, "count": n,
                                        "to_port": ports.sitl_offboard_port})  # fmt: skip
                if opts.progress and now - last_print >= 1.0 and row is not None:
                    last_print = now
                    _progress(row, comp_log.name)
            # in real time, let the SITL write its last rows after the companion finished (in
            # lockstep it cannot advance without the companion: its logs are flushed on SIGTERM)
            if opts.realtime and comp.proc.returncode is not None and not sitl.exited():
                time.sleep(0.3)
        finally:
            for c in [c for c in children if c.name.startswith("cpu_hog")]:
                c.stop(grace_s=1.0)
            for c in reversed(children):  # the SITL first: it flushes its logs on SIGTERM
                c.stop()
            with contextlib.suppress(OSError):
                (out / "pids.json").unlink()
    row = _last_truth_row(out / "truth.csv")
    if row is not None:
        sim_s = float(row.get("t_s", sim_s))
    cpus = [c.cpu_s for c in children if not c.name.startswith("cpu_hog")]
    cpu_s = sum(c for c in cpus if c is not None) if any(c is not None for c in cpus) else None
    by_process = tuple(
        (c.name, c.cpu_s) for c in children if c.cpu_s is not None and not c.name.startswith("cpu_hog")
    )
    return RunResult(
        out,
        sitl.proc.returncode if sitl else None,
        comp.proc.returncode if comp else None,
        time.monotonic() - t0,
        sim_s,
        ended_by,
        cpu_s,
        by_process,
        tuple(hook_events),
    )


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
