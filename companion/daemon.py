"""The companion daemon: the imperative shell around :class:`~companion.core.CompanionCore`.

It owns the MAVLink connections (any pymavlink connection string: the autopilot's, and
optionally the platform's own, ``--platform``; companion/link.py parses each datagram on its
own and speaks to one peer per connection), the tlog, the controller log and the signals. The wall clock is used here only for the shell's own
concerns: discovery heartbeats before the autopilot answers, the link-loss watchdog,
tlog timestamps and the bounded goodbye on SIGTERM. Every flight decision is the core's,
in autopilot time.
"""

from __future__ import annotations

import csv
import select
import signal
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from companion import mav
from companion.core import OUR_COMPONENT, CompanionConfig, CompanionCore, heartbeat
from companion.link import AnswerCache, PeerLink, handle_tick_once
from companion.sequencer import Outcome
from mavsign import SigningGuard


class Tlog:
    """A standard telemetry log (pymavlink / QGroundControl format): per message a big-endian
    uint64 of microseconds since the epoch, then the packed MAVLink frame. Readable by
    ``mavutil.mavlink_connection(path)`` and ``mavlogdump.py``."""

    def __init__(self, path: Path, clock: Callable[[], float]) -> None:
        self._f: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._clock = clock

    def write(self, msgbuf: bytes) -> None:
        usec = int(self._clock() * 1e6) & ~3
        self._f.write(struct.pack(">Q", usec) + bytes(msgbuf))

    def close(self) -> None:
        self._f.close()


class DiagCsv:
    """One row per control step of the flight core's diagnostics (for the paper's figures)."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._w = csv.writer(self._f)
        self._header = False

    def __call__(self, t_s: float, out) -> None:
        diag = out.diag
        if not self._header:
            self._w.writerow(["t_s", "phase", "thrust_n", "p_cmd", "q_cmd", "r_cmd", *diag.fields()])
            self._header = True
        self._w.writerow([f"{t_s:.3f}", out.phase.name, out.thrust_n, *out.rate_frd_rad_s, *diag.as_row()])

    def close(self) -> None:
        self._f.close()


@dataclass(frozen=True, slots=True)
class DaemonOptions:
    connect: str
    platform: str | None = None  # the platform's own connection (None: it is on ``connect``)
    tlog: Path | None = None
    diag_csv: Path | None = None
    discovery_heartbeat_s: float = 1.0
    goodbye_timeout_s: float = 2.0
    goodbye_resend_s: float = 0.5  # the Hold request is sent again until acknowledged


class Daemon:
    def __init__(
        self, cfg: CompanionConfig, opts: DaemonOptions, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.opts = opts
        self.clock = clock
        # one signing guard for every connection: one stream table (docs/SIGNING.md)
        self.signing: SigningGuard | None = None
        if cfg.link.signing_key is not None:
            self.signing = SigningGuard(cfg.link.signing_key, state_file=cfg.link.signing_state_file or None)

        def connect(url: str, link_id: int):
            conn = mav.connect(url, source_system=1, source_component=OUR_COMPONENT)
            if self.signing is not None:
                # outgoing frames signed by pymavlink; incoming ones checked by the guard
                # (signature before timestamp; unsigned frames refused)
                self.signing.attach(conn.mav, sign_outgoing=True, link_id=link_id)
            return conn

        self.conn = connect(opts.connect, 0)
        self.link = PeerLink(self.conn, (1, 1))
        self.platform = PeerLink(connect(opts.platform, 1), (2, 1)) if opts.platform else None
        self.answers = AnswerCache()
        self.tlog = Tlog(opts.tlog, time.time) if opts.tlog else None
        self.diag = DiagCsv(opts.diag_csv) if opts.diag_csv else None
        self.core = CompanionCore(cfg, on_step=self.diag)
        self.link_timeout_s = cfg.link.link_timeout_s
        self._stop = False

    def request_stop(self, *_args) -> None:
        self._stop = True

    def send(self, msg) -> None:
        self.send_all([msg])

    def send_all(self, msgs: list) -> None:
        """Pack with pymavlink (sequence numbers, signing) and write them in one go: a tick's
        commands and its setpoint leave as one datagram, which wakes the autopilot once."""
        bufs = mav.pack_all(self.conn.mav, msgs)
        if self.tlog is not None:
            for buf in bufs:
                self.tlog.write(buf)
        self.link.write(b"".join(bufs))

    def run(self) -> int:
        """Fly until the sequence ends, the link is lost or a signal arrives. Returns the exit code."""
        signal.signal(signal.SIGTERM, self.request_stop)
        signal.signal(signal.SIGINT, self.request_stop)
        last_rx = self.clock()
        last_hb = -1e9
        beacon_blind = True  # the last beacon left before the autopilot's address was known
        heard = False
        try:
            while not self._stop:
                now = self.clock()
                ticking = self.core.inputs.attitude_t_s is not None
                platform_unheard = self.platform is not None and self.platform.peer_address is None
                peer_known = self.link.peer_address is not None
                # a beacon sent before the autopilot was heard went nowhere (udpin): the first
                # one it can hear goes out as soon as its address is known, not a period later
                due = now - last_hb >= self.opts.discovery_heartbeat_s or (beacon_blind and peer_known)
                if (not ticking or platform_unheard) and due:
                    last_hb = now
                    beacon_blind = not peer_known
                    self._send_discovery_heartbeat(autopilot=not ticking)
                msgs = self._receive(0.05)
                if not msgs:
                    if heard and self.clock() - last_rx > self.link_timeout_s:
                        log(f"autopilot link lost: nothing for {self.link_timeout_s:.0f} s; stopping")
                        return 3
                    continue
                for msg in msgs:
                    if self.tlog is not None:
                        self.tlog.write(msg.get_msgbuf())
                    if msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
                        heard = True
                        last_rx = self.clock()
                    outs = handle_tick_once(self.core, self.answers, msg)
                    if outs:
                        self.send_all(outs)
                    if self.core.ticked:
                        self.core.background()  # overlaps the autopilot's next step
                for line in self.core.transitions:
                    log(line)
                self.core.transitions.clear()
                if self.core.finished:
                    return self._report()
            self._goodbye()
            return 0
        finally:
            self.close()

    def _receive(self, timeout_s: float) -> list:
        """The frames of the next autopilot datagram (or chunk of a stream), parsed by pymavlink
        (CRC, signing) on its own; before it, everything the platform's own connection holds.

        The platform's datagrams of a tick are sent before the tick's ATTITUDE (docs/CONTRACTS.md
        "Lockstep"), so draining them first keeps their order with the autopilot's.
        """
        out = self._drain_platform()
        if out:
            return out + self.link.receive()
        if self.platform is None:
            if not self.link.wait(timeout_s):
                return []
        else:
            try:
                select.select([self.link.selectable(), self.platform.selectable()], [], [], timeout_s)
            except (InterruptedError, ValueError):
                return []
            out = self._drain_platform()
        return out + self.link.receive()

    def _drain_platform(self) -> list:
        out: list = []
        if self.platform is not None:
            for _ in range(64):
                msgs = self.platform.receive()
                if not msgs and not self.platform.wait(0.0):
                    break
                out.extend(msgs)
        return out

    def _send_discovery_heartbeat(self, autopilot: bool = True) -> None:
        # Until the autopilot's attitude stream (and with it autopilot time) starts, this wall-clock
        # beacon lets it find us; a lockstep SITL holds at t = 0 until it hears one.  A platform
        # connection behind a router gets it too until the platform is heard.
        if autopilot:
            self.send(heartbeat())
        if self.platform is not None and self.platform.peer_address is None:
            self.platform.write(heartbeat().pack(self.platform.conn.mav))

    def _goodbye(self) -> None:
        """On SIGTERM: leave the vehicle in a safe mode (Hold) before exiting, bounded in time."""
        msgs = self.core.stop_messages()
        if not msgs:
            return
        log("stopping: asking the autopilot for Hold")
        deadline = self.clock() + self.opts.goodbye_timeout_s
        self.send_all(msgs)
        attempt, resend_at = 1, self.clock() + self.opts.goodbye_resend_s
        while self.clock() < deadline:
            if self.clock() >= resend_at:  # not answered yet (lost, or a busy autopilot): again
                self.send_all(self.core.stop_messages(attempt) or msgs)
                attempt, resend_at = attempt + 1, self.clock() + self.opts.goodbye_resend_s
            if not self.link.wait(0.1):
                continue
            for ack in self.link.receive():
                if ack.get_type() == "COMMAND_ACK" and ack.command == msgs[0].command:
                    log(f"Hold: {ack.result}")
                    return

    def _report(self) -> int:
        outcome = self.core.outcome
        reason = self.core.seq.reason
        log(f"sequence ended: {outcome.value if outcome else '?'} {reason}")
        return 0 if outcome is Outcome.LANDED else (1 if outcome is Outcome.ABORTED else 2)

    def close(self) -> None:
        vision = self.core.vision.stats()
        c = self.link.counters
        bad = c.bad_frames + (self.platform.counters.bad_frames if self.platform else 0)
        log(
            f"link: {bad} bad frames dropped, {c.truncated_datagrams} truncated datagrams, "
            f"{c.foreign_datagrams} datagrams from strangers ignored, {self.answers.repeats} repeated "
            f"and {self.answers.stale} overtaken ticks answered from the cache; vision: {vision['frames_ok']} frames, "
            f"{vision['frames_dropped']} dropped, {vision.get('fixes', 0)} fixes; "
            f"{self.core.rejected_samples} samples refused by the flight core"
            + (
                f"; platform connection: {self.platform.counters.foreign_datagrams} datagrams from strangers "
                f"ignored, {self.platform.counters.truncated_datagrams} truncated"
                if self.platform
                else ""
            )
        )
        if self.signing is not None:
            self.signing.close()
            log(f"signing: {self.signing.counts_dict()}")
        if self.tlog is not None:
            self.tlog.close()
        if self.diag is not None:
            self.diag.close()
        self.link.close()
        if self.platform is not None:
            self.platform.close()


def log(text: str) -> None:
    print(f"[companion] {text}", file=sys.stderr, flush=True)
