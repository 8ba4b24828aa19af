"""Acceptance (issue 9.8): a lockstep mission still lands while a seeded fuzzer sends 10,000
datagrams at each of its UDP endpoints.

The runner is given the port block (missions/ports.py, docs/CONTRACTS.md "Port blocks"), so the
fuzzer knows every endpoint of the flight: the SITL's offboard (+2) and GCS (+3) ports, its
platform link's own port (pinned to +6 of the block by the mission's ``[link] platform_bind_port``,
the platform on a link of its own), and the companion's offboard (+0) and platform (+5) ports.
The fuzzer sends from the block's spare port (+4) on 127.0.0.1, paced by the flight's sim time
(the last row of truth.csv) so that its datagrams are spread from just after the lockstep start
to 2 s after the platform first authorises the landing (into the descent: no landing can end
before it), however fast the machine runs.

Each datagram is one of (seeded, precomputed by :func:`fuzz_plan`):

- ``RANDOM``: random bytes, half of them starting with a MAVLink 2 marker and a plausible length;
- ``TRUNCATED``: a pymavlink-packed frame (signed or not) cut short, sometimes followed by another
  whole frame in the same datagram (a partial frame must not swallow it);
- ``CORRUPTED``: a packed frame with 1 to 8 bits flipped, kept only if pymavlink's own decoder
  refuses it (so every one must be counted as bad);
- ``HOSTILE``: a valid frame from a stranger (system 42): a forced disarm, mode changes, a
  take-off, SET_MESSAGE_INTERVAL stopping HEARTBEAT or ATTITUDE, PARAM_SETs of rate gains and
  take-off height, rate setpoints; on a signed flight also signed with a wrong key, with random
  and far-future timestamps (docs/SIGNING.md: a stranger must never lock a signed peer out).

Signed (the runner's default, a fresh key per run) every hostile frame must be refused for its
signature.  Unsigned, the SITL's authority rules (sitl/authority.py) are all that stands between
a stranger and the vehicle; they cover PARAM_SET and SET_MESSAGE_INTERVAL but not commands or
setpoints (a stranger's forced disarm is obeyed, as by PX4 without signing), so the unsigned
flight's hostile frames are the ones those rules are for.
"""

from __future__ import annotations

import contextlib
import enum
import json
import random
import socket
import threading
import tomllib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest
import tomli_w
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from missionfile import loads
from missions.conditions import overlay
from missions.ports import PortBlock, port_block
from missions.runner import RunOptions, _last_truth_row, run
from missions.score import read_events, score_run
from sitl.config import load_physics

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"
STRANGER = (42, 1)  # not a GCS (255), not the companion (1/191), no GCS heartbeat
PER_ENDPOINT = 10_000
FUZZ_FROM_S = 0.2  # sim time: the links are locked on their peers by then
INTO_DESCENT_S = 2.0  # the fuzz ends this long after the landing is first authorised (chi = 1)
PARAM_VALUE = 7.25  # what a stranger's PARAM_SETs would write (never a real value)


class Kind(enum.Enum):
    RANDOM = "random"
    TRUNCATED = "truncated"
    CORRUPTED = "corrupted"
    HOSTILE = "hostile"


class _Sink:
    def write(self, _b: bytes) -> None:  # pymavlink wants a file; the fuzzer sends the bytes itself
        pass


def _packer(src: tuple[int, int], key: bytes | None = None, timestamp: int | None = None) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(_Sink(), srcSystem=src[0], srcComponent=src[1])
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = timestamp if timestamp is not None else 1
    return mav


def _px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def hostile_messages(*, signed_flight: bool) -> list[mavlink.MAVLink_message]:
    """What a stranger sends (module docstring): all of it on a signed flight, the authority
    rules' share on an unsigned one."""
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    ruled = [
        mavlink.MAVLink_command_long_message(1, 1, interval, 0, mavlink.MAVLINK_MSG_ID_HEARTBEAT, -1, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, interval, 0, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1e7, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, interval, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, interval, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e6, 0, 0, 0, 0, 0),
        mavlink.MAVLink_param_set_message(1, 1, b"MC_ROLLRATE_P", PARAM_VALUE, mavlink.MAV_PARAM_TYPE_REAL32),
        mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", PARAM_VALUE, mavlink.MAV_PARAM_TYPE_REAL32),
        mavlink.MAVLink_param_set_message(1, 0, b"MPC_THR_HOVER", PARAM_VALUE, mavlink.MAV_PARAM_TYPE_REAL32),
    ]  # fmt: skip
    if not signed_flight:
        return ruled
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return [
        *ruled,
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, custom, 3, 0, 0, 0, 0, 0),
        mavlink.MAVLink_set_mode_message(1, custom, _px4_mode(4, 6)),  # AUTO.LAND
        mavlink.MAVLink_set_mode_message(1, custom, _px4_mode(1)),  # MANUAL
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 30.0),
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 0b00000111, [1, 0, 0, 0], 0, 0, 0, 0.0),
        mavlink.MAVLink_set_attitude_target_message(2**31, 1, 1, 0b10000000, [0.7, 0.7, 0, 0], 0, 0, 0, 1.0),
        mavlink.MAVLink_named_value_int_message(0, b"LAND_AUTH", 1),
    ]  # fmt: skip


def _wire_frames(rng: random.Random) -> list[mavlink.MAVLink_message]:
    """Frames like the flight's own (the base of truncated and corrupted datagrams)."""
    t_ms = rng.randrange(0, 60_000)
    return [
        mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 157, 393216, 4, 3),
        mavlink.MAVLink_attitude_message(t_ms, 0.01, -0.02, 1.5, 0.1, 0.0, -0.1),
        mavlink.MAVLink_set_attitude_target_message(t_ms, 1, 1, 0b00000111, [1, 0, 0, 0], 0.1, 0, 0, 0.55),
        mavlink.MAVLink_global_position_int_message(t_ms, 473977420, 85455940, 488000, 2500, 50, 0, 0, 9000),
        mavlink.MAVLink_encapsulated_data_message(rng.randrange(65536), bytes(rng.randrange(256) for _ in range(253))),
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 259, 0, 0, 0, 0, 0, 0),
    ]  # fmt: skip


def _refused_by_pymavlink(frame: bytes) -> bool:
    """pymavlink's decoder (CRC, length, unpacking) throws the frame out."""
    mav = mavlink.MAVLink(_Sink())
    mav.robust_parsing = True
    try:
        msgs = mav.parse_buffer(frame) or []
    except mavlink.MAVError:
        return True
    return all(m.get_type() == "BAD_DATA" for m in msgs)


def one_datagram(rng: random.Random, kind: Kind, *, signed_flight: bool) -> bytes:
    """One fuzz datagram of ``kind`` (pure in ``rng``)."""
    if kind is Kind.RANDOM:
        n = rng.randrange(1, 300)
        body = bytes(rng.randrange(256) for _ in range(n))
        if rng.random() < 0.5:  # past the marker check, into the header and length parsing
            body = (
                bytes(
                    [mavlink.PROTOCOL_MARKER_V2, rng.randrange(256), rng.choice((0, 1, rng.randrange(256)))]
                )
                + body
            )
        return body
    key = bytes(rng.randrange(256) for _ in range(32)) if rng.random() < 0.5 else None
    if kind is Kind.HOSTILE:
        msg = rng.choice(hostile_messages(signed_flight=signed_flight))
        if signed_flight and key is not None:  # a wrong key, the timestamp anywhere up to far future
            stamp = rng.choice((1, rng.randrange(2**40), 2**48 - 1 - rng.randrange(1000)))
            return msg.pack(_packer(STRANGER, key, stamp))
        return msg.pack(_packer(STRANGER))
    msg = rng.choice(_wire_frames(rng))
    src = rng.choice(((1, 1), (1, 191), (2, 1), STRANGER))
    frame = bytearray(msg.pack(_packer(src, key)))
    if kind is Kind.TRUNCATED:
        cut = bytes(frame[: rng.randrange(1, len(frame))])
        if rng.random() < 0.3:  # a whole (harmless) frame behind it: the partial frame must not eat it
            cut += mavlink.MAVLink_heartbeat_message(0, 8, 0, 0, 0, 3).pack(
                _packer(STRANGER)
            )  # not a GCS type
        return cut
    while True:  # CORRUPTED: flipped bits, kept only when pymavlink itself refuses the frame
        bad = bytearray(frame)
        for _ in range(rng.randrange(1, 9)):
            i = rng.randrange(len(bad) * 8)
            bad[i // 8] ^= 1 << (i % 8)
        if _refused_by_pymavlink(bytes(bad)):
            return bytes(bad)


def fuzz_plan(seed: int, n: int, *, signed_flight: bool) -> list[tuple[Kind, bytes]]:
    """``n`` datagrams for one endpoint, the kinds in equal shares, in a seeded order."""
    rng = random.Random(seed)
    kinds = [list(Kind)[i % len(Kind)] for i in range(n)]
    rng.shuffle(kinds)
    return [(k, one_datagram(rng, k, signed_flight=signed_flight)) for k in kinds]


@dataclass(frozen=True, slots=True)
class Endpoint:
    name: str  # sitl.<link> or companion.<connection>
    port: int


def endpoints(block: PortBlock) -> tuple[Endpoint, ...]:
    return (
        Endpoint("sitl.offboard", block.sitl_offboard_port),
        Endpoint("sitl.gcs", block.sitl_gcs_port),
        Endpoint("sitl.platform", block.first + 6),  # [link] platform_bind_port of the flown mission
        Endpoint("companion.offboard", block.offboard_port),
        Endpoint("companion.platform", block.platform_port),
    )


class Fuzzer(threading.Thread):
    """Sends each endpoint's plan from ``src_port``, paced by the flight's sim time (truth.csv)."""

    def __init__(
        self, plans: dict[Endpoint, list[tuple[Kind, bytes]]], truth: Path, src_port: int, until_s: float
    ) -> None:
        super().__init__(name="fuzzer", daemon=True)
        self.plans, self.truth, self.src_port, self.until_s = plans, truth, src_port, until_s
        self.sent: dict[str, Counter[Kind]] = {e.name: Counter() for e in plans}
        self.forged: Counter[str] = Counter()  # hostile frames signed with a wrong key, per endpoint
        self.send_errors = 0
        self.first_sim_s: float | None = None
        self.last_sim_s: float | None = None
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()

    def run(self) -> None:
        done = dict.fromkeys(self.plans, 0)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", self.src_port))
            s.setblocking(False)
            while not self._halt.is_set():
                row = _last_truth_row(self.truth)
                sim_s = float(row["t_s"]) if row else 0.0
                share = min(1.0, max(0.0, (sim_s - FUZZ_FROM_S) / (self.until_s - FUZZ_FROM_S)))
                for ep, plan in self.plans.items():
                    target = round(share * len(plan))
                    while done[ep] < target:
                        kind, data = plan[done[ep]]
                        try:
                            s.sendto(data, ("127.0.0.1", ep.port))
                            self.sent[ep.name][kind] += 1
                            self.forged[ep.name] += kind is Kind.HOSTILE and bool(
                                data[2] & mavlink.MAVLINK_IFLAG_SIGNED
                            )
                        except OSError:
                            self.send_errors += 1
                        done[ep] += 1
                        if self.first_sim_s is None:
                            self.first_sim_s = sim_s
                        self.last_sim_s = sim_s
                with contextlib.suppress(OSError):  # what the SITL's GCS link may send us: drop it
                    while s.recv(65535):
                        pass
                self._halt.wait(0.02)


@dataclass(frozen=True, slots=True)
class FuzzedFlight:
    out: Path
    summary: dict
    stop: dict
    events: list[dict]
    fuzzer: Fuzzer
    plans: dict[str, list[tuple[Kind, bytes]]]


def fly_fuzzed(tmp_path: Path, *, signed: bool, seed: int) -> FuzzedFlight:
    out = tmp_path / "run"
    out.mkdir()
    with port_block() as block:
        doc = overlay(tomllib.loads(PAPER.read_text()), {"link": {"platform_bind_port": block.first + 6}})
        mission = tmp_path / "paper-fuzz.toml"
        mission.write_text(tomli_w.dumps(doc))
        plans = {
            ep: fuzz_plan(seed * 100 + i, PER_ENDPOINT, signed_flight=signed)
            for i, ep in enumerate(endpoints(block))
        }
        grant_s = next(t for t, chi in load_physics(loads(mission.read_text())).platform.auth_schedule if chi)
        fuzzer = Fuzzer(plans, out / "truth.csv", block.spare_port, until_s=grant_s + INTO_DESCENT_S)
        fuzzer.start()
        try:
            result = run(
                RunOptions(
                    mission=mission, out=out, ports=block, platform_link=True, progress=False, signed=signed
                )
            )
        finally:
            fuzzer.stop()
            fuzzer.join(timeout=10.0)
    summary = score_run(out, wall_s=result.wall_s)
    events = read_events(out / "events.jsonl")
    stop = next((e for e in reversed(events) if e.get("kind") == "STOP"), {})
    (out / "fuzz.json").write_text(
        json.dumps({k: {kk.value: vv for kk, vv in v.items()} for k, v in fuzzer.sent.items()}, indent=1)
    )
    return FuzzedFlight(out, summary, stop, events, fuzzer, {ep.name: plan for ep, plan in plans.items()})


def hostile_census(plan: list[tuple[Kind, bytes]]) -> Counter[str]:
    """What the hostile datagrams of ``plan`` ask for: PARAM_SET, or the SET_MESSAGE_INTERVAL
    that would stop ATTITUDE (``stop_attitude``), or the message's name."""
    out: Counter[str] = Counter()
    for kind, data in plan:
        if kind is not Kind.HOSTILE:
            continue
        (msg,) = mavlink.MAVLink(_Sink()).parse_buffer(data)
        name = msg.get_type()
        if name == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            attitude = msg.param1 == mavlink.MAVLINK_MSG_ID_ATTITUDE
            name = "stop_attitude" if attitude and (msg.param2 == -1 or msg.param2 > 1e5) else "interval"
        out[name] += 1
    return out


def companion_counts(log_text: str) -> dict[str, int]:
    """The companion's closing "link:" line (companion/daemon.py): what each connection dropped."""
    import re

    line = next((ln for ln in reversed(log_text.splitlines()) if ln.startswith("[companion] link:")), "")
    patterns = {
        "bad_frames": r"(\d+) bad frames dropped",
        "foreign_offboard": r"(\d+) datagrams from strangers ignored",
        "foreign_platform": r"platform connection: (\d+) datagrams from strangers ignored",
    }
    found = {k: re.search(p, line) for k, p in patterns.items()}
    return {k: int(m.group(1)) for k, m in found.items() if m}


def assert_landed_within_the_bounds(s: dict) -> None:
    """The bundled acceptance bounds (tests/e2e/test_missions.py)."""
    assert s["outcome"] == "LANDED", s
    assert s["pad_distance_m"] <= 0.15
    assert abs(s["touchdown_v_z_m_s"]) <= 0.5
    assert s["touchdown_v_h_m_s"] <= 0.3
    assert s["max_tilt_deg"] <= 35.0


def assert_common(f: FuzzedFlight) -> None:
    assert_landed_within_the_bounds(f.summary)
    for log in ("sitl.log", "companion.log"):
        text = (f.out / log).read_text(errors="replace")
        assert "Traceback" not in text, f"{log}:\n{text[-3000:]}"
    sent = f.fuzzer.sent
    assert all(sum(c.values()) == PER_ENDPOINT for c in sent.values()), sent
    assert f.fuzzer.first_sim_s is not None and f.fuzzer.first_sim_s < 1.0
    touchdown = next(e for e in f.events if e["kind"] == "TOUCHDOWN")
    assert f.fuzzer.last_sim_s is not None and f.fuzzer.last_sim_s < touchdown["t_s"]  # all of it in flight
    links = f.stop["links"]
    for name in ("offboard", "gcs", "platform"):
        c, mine = links[name], sent[f"sitl.{name}"]
        bad = sum(v for k, v in c.items() if k.startswith("bad_"))
        assert c["datagrams_in"] >= 0.99 * PER_ENDPOINT, (name, c)
        # every random, truncated and corrupted datagram leaves at least one bad part
        assert bad >= 0.99 * (mine[Kind.RANDOM] + mine[Kind.TRUNCATED] + mine[Kind.CORRUPTED]), (name, c)
    comp = companion_counts((f.out / "companion.log").read_text(errors="replace"))
    # the companion knows its peers' addresses before the fuzz starts: all of it is a stranger's,
    # dropped unread; a few percent never reach it (the kernel drops datagrams while the socket
    # buffer is full: a camera frame's burst of chunks nearly fills it alone)
    assert comp["bad_frames"] == 0, comp
    assert 0.9 * PER_ENDPOINT <= comp["foreign_offboard"] <= PER_ENDPOINT, comp
    assert 0.9 * PER_ENDPOINT <= comp["foreign_platform"] <= PER_ENDPOINT, comp
    assert not [e for e in f.events if e["kind"] == "PARAM" and e.get("value") == pytest.approx(PARAM_VALUE)]
    heartbeats = _autopilot_heartbeats(f.out / "flight.tlog")
    assert heartbeats >= 0.8 * f.summary["sim_time_s"], heartbeats  # 1 Hz all along: never stopped


def _autopilot_heartbeats(tlog: Path) -> int:
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    n = 0
    try:
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            n += (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)
    finally:
        log.close()
    return n


# ------------------------------------------------------------------------- the plan itself
def test_the_plan_is_seeded_and_every_damaged_datagram_is_refused_by_pymavlink():
    a, b = fuzz_plan(7, 400, signed_flight=True), fuzz_plan(7, 400, signed_flight=True)
    assert a == b and a != fuzz_plan(8, 400, signed_flight=True)
    assert Counter(k for k, _ in a) == dict.fromkeys(Kind, 100)
    for kind, data in a:
        if kind is Kind.CORRUPTED:
            assert _refused_by_pymavlink(data)
        if kind is Kind.TRUNCATED:
            mav = mavlink.MAVLink(_Sink())
            mav.robust_parsing = True
            msgs = mav.parse_buffer(data) or []
            good = [
                m for m in msgs if m.get_type() != "BAD_DATA" and not isinstance(m, mavlink.MAVLink_unknown)
            ]
            assert all((m.get_srcSystem(), m.get_srcComponent()) == STRANGER for m in good)


def test_hostile_frames_are_valid_mavlink_from_the_stranger():
    for signed_flight in (False, True):
        plan = fuzz_plan(3, 200, signed_flight=signed_flight)
        hostile = [d for k, d in plan if k is Kind.HOSTILE]
        assert len(hostile) == 50
        for data in hostile:
            mav = mavlink.MAVLink(_Sink())  # no key: signed frames decode, their signature unchecked
            (msg,) = mav.parse_buffer(data)
            assert (msg.get_srcSystem(), msg.get_srcComponent()) == STRANGER
            if not signed_flight:  # only what sitl/authority.py rules on
                assert msg.get_type() in ("COMMAND_LONG", "PARAM_SET")


# ---------------------------------------------------------------------------------- flights
@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_a_signed_lockstep_mission_lands_under_50000_fuzzed_datagrams(tmp_path):
    f = fly_fuzzed(tmp_path, signed=True, seed=1)
    assert_common(f)
    for name in ("offboard", "gcs", "platform"):  # unsigned or wrongly signed: refused, every one
        refused = f.stop["links"][name]["bad_bad_signature"]
        assert refused >= 0.99 * f.fuzzer.sent[f"sitl.{name}"][Kind.HOSTILE], (name, f.stop["links"][name])
    signing = f.stop["signing"]  # the wrongly signed ones reached the guard, and it refused them
    forged = sum(f.fuzzer.forged[f"sitl.{n}"] for n in ("offboard", "gcs", "platform"))
    assert forged > 0.4 * sum(
        f.fuzzer.sent[f"sitl.{n}"][Kind.HOSTILE] for n in ("offboard", "gcs", "platform")
    )
    assert signing["bad_signature"] >= 0.99 * forged, (signing, forged)
    assert signing["accepted"] > 2000, signing  # and the flight's own frames kept flowing
    touchdown_s = next(e["t_s"] for e in f.events if e["kind"] == "TOUCHDOWN")
    before = [e for e in f.events if e["t_s"] < touchdown_s]
    assert not [e for e in before if e["kind"] == "DISARMED"]  # the stranger's disarms: refused
    modes = {e.get("mode") for e in before if e["kind"] == "MODE"}
    assert not modes & {"MANUAL", "POSCTL", "AUTO.LAND"}, modes  # and its mode changes


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_an_unsigned_mission_lands_under_fuzz_and_refuses_strangers_params_and_intervals(tmp_path):
    f = fly_fuzzed(tmp_path, signed=False, seed=2)
    assert_common(f)
    bad = f.stop["bad_input"]
    refused_params = bad.get("PARAM_SET refused: not from a GCS or the companion", 0)
    refused_intervals = bad.get("SET_MESSAGE_INTERVAL refused: not from a GCS or the companion", 0) + bad.get(
        "SET_MESSAGE_INTERVAL refused: would stop another peer's stream", 0
    )
    # the platform link's frames go to the platform system alone (it takes no commands)
    census = {n: hostile_census(f.plans[f"sitl.{n}"]) for n in ("offboard", "gcs")}
    param_sets = census["offboard"]["PARAM_SET"] + census["gcs"]["PARAM_SET"]
    assert refused_params >= 0.99 * param_sets, (bad, census)
    assert refused_intervals >= 0.99 * census["offboard"]["stop_attitude"], (
        bad,
        census,
    )  # the control stream
