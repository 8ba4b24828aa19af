"""The vision path across a process boundary: a camera process (the SITL's camera participant
1/100 plus an autopilot stand-in sending ATTITUDE and DISTANCE_SENSOR) streams over real UDP on
127.0.0.1 to the companion's VisionFrontEnd in this process, in lockstep (the camera process
waits for one answer per tick, as the SITL does).

The vehicle hovers 2.5 m over the moving platform while rocking in roll at up to 1.9 rad/s,
and the camera's exposure-to-send latency is 50 ms: every fix must match the truth at its
exposure time within max(2 % of range, 5 cm).
"""

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from scipy.spatial.transform import Rotation

pytestmark = pytest.mark.timeout(90)

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 2.0
TICK_S = 0.01
LATENCY_S = 0.05


def truth(t_s):
    """Vehicle (body origin NED, roll/pitch/yaw) and platform (deck top centre, heading) at t."""
    plat = (0.5 * t_s, 0.2 * t_s, 0.0)
    plat_yaw = 0.2 + 0.05 * t_s
    roll = 0.3 * math.sin(2 * math.pi * 1.0 * t_s)
    euler = (roll, -0.05, 0.4)
    p_body = (plat[0] - 0.3, plat[1] + 0.2, -2.5)
    return p_body, euler, plat, plat_yaw


def slant_range_m(p_body, euler):
    """The body z ray to the deck plane (the deck covers the ray's footprint here)."""
    r3 = Rotation.from_euler("ZYX", euler[::-1]).as_matrix()[:, 2]
    return -p_body[2] / r3[2]


def serve(port_file: str) -> None:
    """The camera process: answer the companion, tick the camera, lockstep on its replies."""
    from sitl.camera_config import CameraConfig
    from sitl.imagestream import CameraParticipant

    cam = CameraParticipant(CameraConfig(latency_s=LATENCY_S), seed=4)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10.0)
    Path(port_file).write_text(str(sock.getsockname()[1]))
    enc = {c: mavlink.MAVLink(None, srcSystem=1, srcComponent=c) for c in (1, 100)}
    parser = mavlink.MAVLink(None)
    peer = None

    def send(msgs, comp):
        for m in msgs:
            sock.sendto(m.pack(enc[comp]), peer)
            enc[comp].seq = (enc[comp].seq + 1) % 256

    def take(data):
        for m in parser.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                send(cam.handle(m) or [], 100)

    while not cam.streaming:  # the companion's requests: stream + CAMERA_INFORMATION
        data, peer = sock.recvfrom(65535)
        take(data)
    for k in range(round(DURATION_S / TICK_S) + 1):
        t = k * TICK_S
        p_body, euler, plat, plat_yaw = truth(t)
        q = tuple(Rotation.from_euler("ZYX", euler[::-1]).as_quat(scalar_first=True))
        w = SimpleNamespace(
            vehicle=SimpleNamespace(p_ned_m=p_body, q_wxyz=q),
            platform=SimpleNamespace(p_ned_m=plat, yaw_rad=plat_yaw),
        )
        send(cam.on_tick(t, w), 100)
        ms = round(t * 1000)
        cm = round(slant_range_m(p_body, euler) * 100)
        send([mavlink.MAVLink_distance_sensor_message(ms, 10, 4000, cm, 0, 0, 25, 0)], 1)
        send([mavlink.MAVLink_attitude_message(ms, *euler, 0, 0, 0)], 1)
        data, _ = sock.recvfrom(65535)  # lockstep: one answer per ATTITUDE
        take(data)
    sock.close()


def test_fixes_over_udp_match_the_truth_at_exposure(tmp_path):
    from companion.vision import VisionFrontEnd
    from companion.vision_config import VisionConfig

    port_file = tmp_path / "port"
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); from tests.e2e.test_vision_wire import serve; serve({str(port_file)!r})"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}
    )
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(400):  # bounded wait for the camera process to bind
            if (port_file.exists() and port_file.read_text()) or proc.poll() is not None:
                break
            time.sleep(0.025)
        addr = ("127.0.0.1", int(port_file.read_text()))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(10.0)
        fe = VisionFrontEnd(VisionConfig(range_sigma_m=0.01))  # the stand-in's range is exact
        me = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        parser = mavlink.MAVLink(None)
        # CAMERA_INFORMATION first, then the stream
        for m in reversed(fe.start_messages()):
            sock.sendto(m.pack(me), addr)
            me.seq += 1
        fixes, arrivals, ticks, last_tick_s = [], [], 0, -TICK_S
        while ticks <= round(DURATION_S / TICK_S):
            data, _ = sock.recvfrom(65535)
            for m in parser.parse_buffer(data) or []:
                fix = fe.on_message(m)
                if fix is not None:  # a tick's camera messages come before its ATTITUDE
                    fixes.append(fix)
                    arrivals.append(last_tick_s + TICK_S)
                if m.get_type() == "ATTITUDE":
                    last_tick_s = m.time_boot_ms / 1000.0
                    ticks += 1
                    sock.sendto(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(me), addr)
                    me.seq = (me.seq + 1) % 256
        assert proc.wait(timeout=20) == 0
    finally:
        sock.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)

    assert fe.intrinsics is not None and fe.intrinsics.fx_px == pytest.approx(320.0, rel=1e-6)
    assert fe.link.frames_dropped == 0 and fe.link.frames_ok >= 55
    assert len(fixes) >= 55  # 30 Hz for 2 s, less the latency
    roll_rates = []
    for fix, arrived in zip(fixes, arrivals):
        assert arrived - fix.t_s == pytest.approx(LATENCY_S, abs=1e-6)
        p_body, euler, plat, plat_yaw = truth(fix.t_s)
        p_true = np.asarray(plat) - np.asarray(p_body)
        err = np.linalg.norm(np.asarray(fix.p_rel_ned_m) - p_true)
        assert err <= max(0.02 * np.linalg.norm(p_true), 0.05), (fix, err)
        assert abs(math.remainder(fix.yaw_rel_rad - (plat_yaw - euler[2]), 2 * math.pi)) < math.radians(3)
        roll_rates.append(abs(0.3 * 2 * math.pi * math.cos(2 * math.pi * fix.t_s)))
    # the manoeuvre was real: taking the attitude at arrival would have been 0.05 s * rate off
    assert max(roll_rates) > 1.5


def _free_udp_ports(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def test_the_sitl_process_streams_its_camera_to_the_front_end():
    """``python -m sitl --lockstep``: the request reaches 1/100 through the SITL's routing, and
    CAMERA_INFORMATION and whole frames come back on the offboard link (vehicle on the ground)."""
    from companion.vision import VisionFrontEnd
    from companion.vision_config import VisionConfig

    offboard, bind_off, gcs, bind_gcs = _free_udp_ports(4)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", offboard))
    sock.settimeout(10.0)
    cmd = [sys.executable, "-m", "sitl", "--lockstep", "--duration", "1.5"]
    cmd += ["--offboard-port", str(offboard), "--bind-offboard-port", str(bind_off)]
    cmd += ["--gcs-port", str(gcs), "--bind-gcs-port", str(bind_gcs)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    fe = VisionFrontEnd(VisionConfig())
    me = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    parser = mavlink.MAVLink(None)

    def send(m, addr):
        sock.sendto(m.pack(me), addr)
        me.seq = (me.seq + 1) % 256

    try:
        addr, last_ms = None, 0
        while last_ms < 1400:
            data, addr = sock.recvfrom(65535)
            if me.seq == 0:
                send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3), addr)
                for m in fe.start_messages():
                    send(m, addr)
            for m in parser.parse_buffer(data) or []:
                fe.on_message(m)
                if m.get_type() == "ATTITUDE" and m.get_srcComponent() == 1:
                    last_ms = m.time_boot_ms
                    send(
                        mavlink.MAVLink_set_attitude_target_message(
                            last_ms, 1, 1, 128, [0, 0, 0, 0], 0, 0, 0, 0.0
                        ),
                        addr,
                    )
    finally:
        sock.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    assert fe.intrinsics is not None and fe.intrinsics.width_px == 640
    assert fe.link.frames_ok >= 35 and fe.link.frames_dropped == 0  # 30 Hz for ~1.4 s
    assert fe.counters.frames_decoded == fe.link.frames_ok
