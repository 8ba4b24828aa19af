"""Discovery (companion/daemon.py): until the autopilot's attitude stream starts, the companion
beacons a HEARTBEAT every ``discovery_heartbeat_s``; on a udpin link a beacon sent before the
autopilot was heard goes nowhere, so the first one it can hear leaves as soon as its address is
known, not a period later (a lockstep SITL holds its clock until it hears one)."""

from __future__ import annotations

import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from companion.core import load_companion_config
from companion.daemon import Daemon, DaemonOptions
from missions.runner import free_udp_ports


def test_the_first_autopilot_heartbeat_is_answered_at_once_not_a_beacon_period_later() -> None:
    (port,) = free_udp_ports(1)
    period_s = 60.0  # a beacon period far beyond the test: only the prompt answer can arrive
    daemon = Daemon(
        load_companion_config(None),
        DaemonOptions(connect=f"udpin:127.0.0.1:{port}", discovery_heartbeat_s=period_s),
    )
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(0.2)
    mav = mavlink.MAVLink(None, 1, 1)
    answers: list[float] = []

    def autopilot() -> None:
        try:
            time.sleep(0.3)  # the daemon's first beacon has gone out, to nobody
            sent = time.monotonic()
            hb = mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3
            )
            ap.sendto(hb.pack(mav), ("127.0.0.1", port))
            parser = mavlink.MAVLink(None)
            while time.monotonic() - sent < 5.0 and not answers:
                try:
                    data = ap.recv(65535)
                except TimeoutError:
                    continue
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.get_srcComponent() != 1:
                        answers.append(time.monotonic() - sent)
        finally:
            daemon.request_stop()

    th = threading.Thread(target=autopilot, daemon=True)
    th.start()
    try:
        assert daemon.run() == 0
    finally:
        th.join(timeout=10)
        ap.close()
    assert answers, f"no HEARTBEAT came back within 5 s (the beacon period is {period_s:.0f} s)"
    assert answers[0] < 5.0
