"""Real-time factor of the lockstep SITL (physics + autopilot + telemetry over real UDP, no camera).

``python benchmarks/bench_sitl.py [--runs 5] [--sim-s 20]``

Each run starts ``python -m sitl --lockstep --no-camera`` on ephemeral ports and flies it with a
scripted hover client in this process: arm, ~1 s of setpoints, OFFBOARD, climb to 2 m and hold
(a vertical PD on LOCAL_POSITION_NED and a level-attitude P on ATTITUDE), answering every
ATTITUDE with one SET_ATTITUDE_TARGET as the lockstep contract requires.  The client walks the
MAVLink 2 frame headers itself and decodes only ATTITUDE and LOCAL_POSITION_NED, so that its
own cost stays small next to the SITL's.

Printed: per-tick wall time (median, p99) and real-time factor of each run, their median, and the
same for the baseline measured in this process: the SITL's physics alone (one control tick of
``FlightControl.advance``: 10 RK4 steps with contact, the 1 kHz rate loop, the mixer),
interpreted and compiled (sitl/kernel.py), with the ratio of the two; then the floor set by the machine: a UDP round trip to an echo process, which
a lockstep tick pays on top of its physics (a SITL with zero shell cost would still be capped at
0.01 s / (physics + round trip)).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from benchstats import p99
from pymavlink.dialects.v20 import common as mavlink

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: issue 12's aim for the SITL's lockstep tick without the camera (x real time)
RTF_AIM = 40.0

_ATT = struct.Struct("<Iffffff")
_LPN = struct.Struct("<Iffffff")


def _frames(data: bytes):
    """(msgid, payload) of the MAVLink 2 frames in a datagram (zero-trimmed payloads padded)."""
    i, n = 0, len(data)
    while i + 12 <= n and data[i] == 0xFD:
        ln = data[i + 1]
        signed = data[i + 2] & 1
        msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        yield msgid, data[i + 10 : i + 10 + ln]
        i += 12 + ln + (13 if signed else 0)


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc), s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_run(
    sim_s: float, spin_us: int = 0, sitl_repo: Path = REPO, physics_kernel: str = "compiled"
) -> tuple[list[float], float, float, float]:
    """Per-tick wall times (s), the run's real-time factor, and the SITL's and the client's CPU
    time per tick (s).  ``sitl_repo``: the checkout whose ``sitl`` package runs (A/B comparisons;
    the client is always this one)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10.0)
    port = sock.getsockname()[1]
    with tempfile.TemporaryDirectory() as tmp:
        text = (REPO / "missions" / "paper.toml").read_text()
        text = text.replace("offboard_port = 14540", f"offboard_port = {port}\noffboard_bind_port = 0")
        text = text.replace(
            "gcs_port = 14550", "gcs_port = 9\ngcs_bind_port = 0"
        )  # discard port: nobody listens
        knows_kernel = "physics_kernel" in (sitl_repo / "sitl" / "autopilot_config.py").read_text()
        kernel_key = f'\nphysics_kernel = "{physics_kernel}"' if knows_kernel else ""  # (older checkouts)
        text = text.replace("\n[sitl]", f"\n[sitl]\nlockstep_spin_us = {spin_us}{kernel_key}", 1)
        if f"lockstep_spin_us = {spin_us}" not in text:
            raise SystemExit("bench_sitl: missions/paper.toml has no [sitl] table to set lockstep_spin_us in")
        mission = Path(tmp) / "bench.toml"
        mission.write_text(text)
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl", str(mission), "--lockstep", "--no-camera"],
            cwd=sitl_repo,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            cpu0: list[float] = []
            ticks, rtf, client_cpu = _fly(sock, sim_s, lambda: cpu0.append(_cpu_s(proc.pid)))
            sitl_cpu = (_cpu_s(proc.pid) - cpu0[0]) / max(1, len(ticks))
            return ticks, rtf, sitl_cpu, client_cpu
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
            sock.close()


def _fly(sock: socket.socket, sim_s: float, on_first=lambda: None) -> tuple[list[float], float, float]:
    from sitl.link import FrameEncoder  # the SITL's framer (byte for byte pymavlink's, cheaper)

    mav = FrameEncoder(1, 191)
    data, peer = sock.recvfrom(65535)  # the SITL's wall-clock heartbeat
    sock.sendto(mav.pack(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3)), peer)
    z = vz = 0.0
    z_home = None
    ticks: list[float] = []
    t_first = t_prev = None
    end_ms = round(sim_s * 1000)
    while True:
        data, peer = sock.recvfrom(65535)
        att = None
        for msgid, payload in _frames(data):
            if msgid == 32:
                _, _, _, z, _, _, vz = _LPN.unpack(payload.ljust(28, b"\0"))
            elif msgid == 30:
                att = _ATT.unpack(payload.ljust(28, b"\0"))
        if att is None:
            continue
        t_ms, roll, pitch = att[0], att[1], att[2]
        now = time.perf_counter()
        if t_first is None:
            t_first = now
            on_first()
            cpu_first = time.process_time()
        elif t_prev is not None:
            ticks.append(now - t_prev)
        t_prev = now
        if z_home is None:
            z_home = z
        if t_ms == 300:
            sock.sendto(
                mav.pack(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)), peer
            )
        if t_ms == 1500:
            sock.sendto(
                mav.pack(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)), peer
            )
        # hover 2 m above home: vertical PD around the hover thrust, level attitude
        thrust = 0.5 + 0.08 * (z - (z_home - 2.0)) + 0.12 * vz if t_ms >= 1500 else 0.3
        thrust = min(0.9, max(0.1, thrust))
        rates = (-4.0 * roll, -4.0 * pitch, 0.0)
        sp = mavlink.MAVLink_set_attitude_target_message(
            t_ms, 1, 1, 128, [0.0, 0.0, 0.0, 0.0], *rates, thrust
        )
        sock.sendto(mav.pack(sp), peer)
        if t_ms >= end_ms:
            wall = now - t_first
            if abs(z - (z_home - 2.0)) > 0.5:
                raise RuntimeError(f"the hover client did not hold 2 m (z = {z:.2f}, home {z_home:.2f})")
            return ticks, (t_ms / 1000.0) / wall, (time.process_time() - cpu_first) / max(1, len(ticks))


_ECHO = (
    "import socket, sys\n"
    "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('127.0.0.1', 0))\n"
    "print(s.getsockname()[1], flush=True)\n"
    "while True:\n"
    "    d, a = s.recvfrom(2048)\n"
    "    if d == b'q': break\n"
    "    s.sendto(d, a)\n"
)


def udp_round_trip(n: int = 2000) -> list[float]:
    """Round trips of a 300-byte datagram to an echo process and back (s): the wakeup cost that
    every lockstep tick pays at least once each way, whatever the SITL does."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(5.0)
    try:
        addr = ("127.0.0.1", int(echo.stdout.readline()))
        data = bytes(300)
        rts = []
        for _ in range(n):
            a = time.perf_counter()
            sock.sendto(data, addr)
            sock.recvfrom(2048)
            rts.append(time.perf_counter() - a)
        sock.sendto(b"q", addr)
        echo.wait(timeout=5)
        return rts
    finally:
        if echo.poll() is None:
            os.kill(echo.pid, signal.SIGKILL)
            echo.wait(timeout=5)
        sock.close()


def physics_baseline(sim_s: float, compiled: bool = False) -> tuple[list[float], float]:
    """The SITL's physics alone: FlightControl.advance of hover ticks, timed in this process
    (``compiled``: the free-flight steps in sitl/kernel.py's compiled call, as the SITL runs them)."""
    import numpy as np

    from sitl import autopilot as ap
    from sitl.autopilot_config import AutopilotConfig
    from sitl.config import load_physics
    from sitl.dynamics import initial_state
    from sitl.flightcontrol import FlightControl
    from sitl.params import make_store, sitl_param_specs

    phys = load_physics(None)
    fc = FlightControl(
        phys, AutopilotConfig(), make_store(sitl_param_specs(AutopilotConfig(), phys)), compiled=compiled
    )
    rng = np.random.default_rng(1)
    v = replace(initial_state(phys.vehicle), p_ned_m=(-4.0, -2.0, -1.0))
    landed = None
    est = fc.estimate(0, v, landed, rng)
    hover = phys.vehicle.mass_kg * phys.world.gravity_m_s2 / fc.world.params.thrust_max_n
    demand = ap.ControlDemand(ap.DemandKind.RATES, (0.0, 0.0, 0.0), hover)
    ticks = []
    n = round(sim_s * 100)
    v0 = v
    t0 = time.perf_counter()
    for k in range(n):
        if k % 100 == 0:
            v, landed = v0, None  # back to 1 m above the deck: free flight (held, it drifts down and crashes)
        a = time.perf_counter()
        r = fc.advance(k * 10_000, 10_000, 10, v, landed, demand, est, rng)
        v, landed = r.state, r.landed
        ticks.append(time.perf_counter() - a)
    if landed is not None:
        raise RuntimeError("bench_sitl: the physics baseline touched down: it must time free flight")
    return ticks, sim_s / (time.perf_counter() - t0)


def main() -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap_.add_argument("--runs", type=int, default=5)
    ap_.add_argument("--sim-s", type=float, default=20.0)
    ap_.add_argument("--spin-us", type=int, default=0, help="[sitl] lockstep_spin_us of the SITL (default 0)")
    ap_.add_argument(
        "--physics-kernel",
        choices=("compiled", "interpreted", "auto"),
        default="compiled",
        help="[sitl] physics_kernel of the SITL (default compiled: the tick of a long run; not set for a "
        "--sitl-repo that predates the key)",
    )
    ap_.add_argument(
        "--sitl-repo",
        type=Path,
        default=REPO,
        help="run the SITL of another checkout, e.g. a git worktree of an older commit (default: this one)",
    )
    ap_.add_argument(
        "--pin-cpu",
        type=int,
        default=None,
        help="run this process, the SITL and the echo on this one CPU (lockstep never runs them at once; "
        "a same-core wakeup is ~10x cheaper than a cross-core one on small VMs)",
    )
    args = ap_.parse_args()
    if args.pin_cpu is not None:
        os.sched_setaffinity(0, {args.pin_cpu})  # inherited by the subprocesses
    base_ticks, base_rtf = physics_baseline(args.sim_s)
    physics_baseline(0.1, compiled=True)  # numba's import and cache load, not timed
    kern_ticks, kern_rtf = physics_baseline(args.sim_s, compiled=True)
    rtfs, all_ticks, sitl_cpus, client_cpus = [], [], [], []
    for i in range(args.runs):
        ticks, rtf, sitl_cpu, client_cpu = one_run(
            args.sim_s, args.spin_us, args.sitl_repo.resolve(), args.physics_kernel
        )
        rtfs.append(rtf)
        all_ticks += ticks
        sitl_cpus.append(sitl_cpu)
        client_cpus.append(client_cpu)
        print(
            f"run {i + 1}: {args.sim_s:.0f} s sim, tick median {statistics.median(ticks) * 1e6:7.1f} us, "
            f"p99 {p99(ticks) * 1e6:7.1f} us, real-time factor {rtf:5.1f}x; CPU per tick: "
            f"SITL {sitl_cpu * 1e6:6.1f} us, client {client_cpu * 1e6:6.1f} us"
        )
    rtf_med = statistics.median(rtfs)
    pinned = f"pinned to CPU {args.pin_cpu}" if args.pin_cpu is not None else "not pinned"
    print(
        f"SITL lockstep (physics + autopilot + telemetry over UDP, scripted hover client, no camera, "
        f"spin {args.spin_us} us, {pinned}, physics {args.physics_kernel}): "
        f"tick median {statistics.median(all_ticks) * 1e6:.1f} us, p99 {p99(all_ticks) * 1e6:.1f} us, "
        f"real-time factor median {rtf_med:.1f}x over {args.runs} runs"
    )
    print(
        f"baseline, physics alone (10 RK4 steps + contact + 1 kHz rate loop + mixer per tick): "
        f"tick median {statistics.median(base_ticks) * 1e6:.1f} us, p99 {p99(base_ticks) * 1e6:.1f} us, "
        f"real-time factor {base_rtf:.1f}x"
    )
    print(
        f"the same, compiled (sitl/kernel.py, the SITL's default): tick median "
        f"{statistics.median(kern_ticks) * 1e6:.1f} us, p99 {p99(kern_ticks) * 1e6:.1f} us, "
        f"real-time factor {kern_rtf:.1f}x ({statistics.median(base_ticks) / statistics.median(kern_ticks):.1f}x "
        "faster a tick)"
    )
    sitl_cpu = statistics.median(sitl_cpus)
    print(
        f"SITL CPU per tick (median of runs) {sitl_cpu * 1e6:.1f} us, i.e. {0.01 / sitl_cpu:.1f}x real time "
        f"on one core if the client and the wakeups were free; client CPU per tick "
        f"{statistics.median(client_cpus) * 1e6:.1f} us"
    )
    print(f"ratio SITL / physics-alone real-time factor: {rtf_med / base_rtf:.2f}")
    # issue 12's aim, on wall time (as printed above) and on this process's CPU (load-proof)
    print(
        f"aim (issue 12): lockstep tick without the camera >= {RTF_AIM:.0f}x real time over UDP: "
        f"{'met' if rtf_med >= RTF_AIM else 'missed'} on the wall ({rtf_med:.1f}x), "
        f"{'met' if 0.01 / sitl_cpu >= RTF_AIM else 'missed'} on the SITL's CPU ({0.01 / sitl_cpu:.1f}x: "
        f"{sitl_cpu * 1e6:.0f} us a tick against {0.01 / RTF_AIM * 1e6:.0f})"
    )
    rts = udp_round_trip()
    rt = statistics.median(rts)
    phys = statistics.median(base_ticks)
    print(
        f"floor: UDP round trip between two processes median {rt * 1e6:.1f} us, p99 "
        f"{p99(rts) * 1e6:.1f} us; physics alone + one round trip per tick = "
        f"{0.01 / (phys + rt):.1f}x real time at best without spinning"
    )
    if not math.isfinite(rtf_med):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
