"""The companion daemon as a process against the SITL as a process (real time, real UDP on 127.0.0.1).

A third party, pymavlink's mavutil listening on the SITL's GCS link, is the judge of what the
autopilot does: the vehicle's own HEARTBEAT shows its mode.
"""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from missions.runner import free_udp_ports

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"

pytestmark = pytest.mark.timeout(120)


def stop(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


class Rig:
    """A real-time SITL, a companion, and a pymavlink observer on the GCS link."""

    def __init__(self, tmp: Path, sitl_mission: Path = PAPER, companion_mission: Path = PAPER) -> None:
        off, gcs, boff, bgcs = free_udp_ports(4)
        self.gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255, dialect="common")
        self.sitl = subprocess.Popen(
            [sys.executable, "-m", "sitl", str(sitl_mission), "--no-camera", "--offboard-port", str(off),
             "--gcs-port", str(gcs), "--bind-offboard-port", str(boff), "--bind-gcs-port", str(bgcs)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self.companion = subprocess.Popen(
            [sys.executable, "-m", "companion", "--connect", f"udpin:127.0.0.1:{off}", "--mission", str(companion_mission),
             "--log", str(tmp / "flight.tlog")],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip

    def wait_mode(self, mode: str, timeout_s: float) -> bool:
        """True once the autopilot's heartbeat shows ``mode`` (pymavlink's PX4 name)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            hb = self.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            from_autopilot = hb is not None and (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            if from_autopilot and mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == mode:
                return True
        return False

    def close(self) -> None:
        stop(self.companion)
        stop(self.sitl)
        self.gcs.close()


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    try:
        yield r
    finally:
        r.close()


def test_sigterm_leaves_the_flying_vehicle_in_hold(rig):
    assert rig.wait_mode("OFFBOARD", 40.0), "the companion takes the vehicle into OFFBOARD"
    rig.companion.terminate()
    assert rig.companion.wait(timeout=10) == 0
    # 15 s: the observer reads the telemetry that queued on its socket meanwhile, in order
    assert rig.wait_mode("LOITER", 15.0), "after SIGTERM the autopilot is in Hold"
    out = rig.companion.stdout.read()
    assert "asking the autopilot for Hold" in out


def test_loss_of_the_autopilot_link_stops_the_companion_cleanly(rig):
    assert rig.wait_mode("TAKEOFF", 30.0)
    rig.sitl.terminate()
    rig.sitl.wait(timeout=10)
    assert rig.companion.wait(timeout=15) == 3
    assert "autopilot link lost" in rig.companion.stdout.read()


def test_a_missing_mission_file_is_named(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(tmp_path / "nope.toml")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert p.returncode == 2
    assert "nope.toml: mission file not found" in p.stderr


def test_an_unknown_companion_key_is_refused_with_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[companion]\nsearch_altitude = 3.0\n")
    p = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2
    assert "bad.toml: [companion] search_altitude: unknown key" in p.stderr


KEY = "42" * 32


def signed_mission(tmp: Path, sitl_key: str, companion_key: str | None) -> tuple[Path, Path]:
    text = PAPER.read_text()
    sitl = tmp / "sitl.toml"
    signed, n = re.subn(r"(?m)^\[link\][^\n]*\n", f'[link]\nsigning_key_hex = "{sitl_key}"\n', text, count=1)
    assert n == 1, "paper.toml has a [link] table"
    sitl.write_text(signed)
    comp = tmp / "companion.toml"
    comp.write_text(
        text + (f'\n[companion.link]\nsigning_key_hex = "{companion_key}"\n' if companion_key else "")
    )
    return sitl, comp


def test_with_mavlink2_signing_on_both_sides_the_companion_flies(tmp_path):
    sitl, comp = signed_mission(tmp_path, KEY, KEY)
    r = Rig(tmp_path, sitl, comp)
    try:
        assert r.wait_mode("OFFBOARD", 40.0)
    finally:
        r.close()


def test_an_unsigned_companion_is_refused_by_a_signing_autopilot(tmp_path):
    sitl, comp = signed_mission(tmp_path, KEY, None)
    r = Rig(tmp_path, sitl, comp)
    try:
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline:
            hb = r.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcSystem() == 1:
                assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "unsigned arm refused"
    finally:
        r.close()


def test_a_bad_signing_key_is_refused_with_its_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[companion.link]\nsigning_key_hex = "abc"\n')
    p = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2 and "[companion.link]" in p.stderr and "64 hex digits" in p.stderr


# ------------------------------------------------------------- the link (issue 9.3, 9.2)
class FakeAutopilot:
    """A UDP endpoint that frames like the autopilot 1/1 (pymavlink) and talks to one companion."""

    def __init__(self, companion_port: int, sysid: int = 1) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.mavlink = mavlink2
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", companion_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True

    def frame(self, msg) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def heartbeat(self) -> None:
        m = self.mavlink
        self.send_raw(
            self.frame(m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 0, 0, 3, 3))
        )

    def attitude(self, time_boot_ms: int) -> bytes:
        return self.frame(self.mavlink.MAVLink_attitude_message(time_boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    def datagrams(self, seconds: float) -> list[list]:
        """Every datagram received within ``seconds``, as lists of frames."""
        out = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                break
            out.append([f for f in (self.parser.parse_buffer(data) or []) if f.get_type() != "BAD_DATA"])
        return out

    def answer_to(self, time_boot_ms: int, timeout_s: float = 5.0) -> list | None:
        """The frames of the datagram that carries the answer to ATTITUDE ``time_boot_ms``."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            for frames in self.datagrams(min(left, 0.2)):
                if any(
                    f.get_type() == "SET_ATTITUDE_TARGET" and f.time_boot_ms == time_boot_ms for f in frames
                ):
                    return frames
        return None

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def companion_alone(tmp_path):
    """A companion process listening on a free port, found by a fake autopilot."""
    (port,) = free_udp_ports(1)
    proc = subprocess.Popen(
        [sys.executable, "-m", "companion", "--connect", f"udpin:127.0.0.1:{port}", "--mission", str(PAPER),
         "--log", str(tmp_path / "flight.tlog")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    ap = FakeAutopilot(port)
    try:
        deadline = time.monotonic() + 30.0  # the process imports numpy, scipy, OpenCV first
        while time.monotonic() < deadline:
            ap.heartbeat()
            if ap.datagrams(0.3):
                break
        else:
            pytest.fail("the companion never answered the autopilot's HEARTBEAT")
        yield proc, ap
    finally:
        stop(proc)
        ap.close()


def test_a_truncated_datagram_does_not_swallow_the_next_attitude(companion_alone):
    proc, ap = companion_alone
    ap.send_raw(ap.attitude(100))
    assert ap.answer_to(100) is not None
    whole = ap.attitude(110)
    ap.send_raw(whole[:12])  # a datagram that ends inside a frame
    ap.send_raw(ap.attitude(120))
    assert ap.answer_to(120) is not None, "the ATTITUDE after the truncated datagram is answered"
    stop(proc)
    assert "1 truncated datagrams" in proc.stdout.read()


def test_a_stranger_gets_nothing_back_and_its_frames_are_ignored(companion_alone):
    proc, ap = companion_alone
    stranger = FakeAutopilot(ap.dest[1])  # even one that claims to be the autopilot 1/1
    try:
        stranger.heartbeat()
        stranger.send_raw(stranger.attitude(5000))
        ap.send_raw(ap.attitude(200))
        assert ap.answer_to(200) is not None
        got = ap.datagrams(1.0)
        assert not any(
            f.get_type() == "SET_ATTITUDE_TARGET" and f.time_boot_ms == 5000 for d in got for f in d
        )
        ap.send_raw(ap.attitude(210))
        assert ap.answer_to(210) is not None, "the autopilot's own ticks are still answered"
        assert stranger.datagrams(1.0) == [], "nothing is ever sent to the stranger"
    finally:
        stranger.close()
    stop(proc)
    assert "2 datagrams from strangers ignored" in proc.stdout.read()


def fields(frames: list) -> list[tuple[str, dict]]:
    return [(f.get_type(), {k: v for k, v in f.to_dict().items() if k != "mavpackettype"}) for f in frames]


def test_a_repeated_attitude_is_answered_with_the_same_setpoint_and_state_unchanged(companion_alone):
    proc, ap = companion_alone
    for k in (300, 310):
        ap.send_raw(ap.attitude(k))
        assert ap.answer_to(k) is not None
    ap.send_raw(ap.attitude(320))
    first = ap.answer_to(320)
    ap.send_raw(ap.attitude(320))  # the lockstep SITL's resend, or a duplicated datagram
    again = ap.answer_to(320)
    assert first is not None and again is not None and fields(again) == fields(first)
    ap.send_raw(ap.attitude(340))
    newest = ap.answer_to(340)
    ap.send_raw(ap.attitude(330))  # overtaken on the link: answered, the core not stepped back
    late = ap.answer_to(330)
    assert newest is not None and late is not None and [f.get_type() for f in late] == ["SET_ATTITUDE_TARGET"]
    assert {**fields(late)[0][1], "time_boot_ms": 340} == fields(newest)[-1][1], "the latest setpoint"
    stop(proc)
    out = proc.stdout.read()
    assert "1 repeated and 1 overtaken ticks answered from the cache" in out, out
