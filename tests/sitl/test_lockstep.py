"""Lockstep exactly as docs/CONTRACTS.md "Lockstep" says, and deterministic runs."""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavsign.guard import SigningGuard
from sitl.app import SitlApp
from sitl.autopilot_config import LinkConfig, ShellConfig, SitlConfig
from sitl.clock import LockstepTimeout
from sitl.netem import NetemConfig
from sitl.truthlog import COLUMNS
from tests.sitl.test_protocol_udp import Client, running_app

pytestmark = pytest.mark.timeout(60)


def next_attitude(client: Client, timeout: float = 2.0) -> tuple[mavlink.MAVLink_message | None, list]:
    """(the next ATTITUDE from 1/1, the messages before it); a TIMESYNC request of 1/1 (the
    lockstep barrier over an impaired link) is answered as it is read, as the companion does."""
    before = []
    end = time.monotonic() + timeout
    while (left := end - time.monotonic()) > 0:
        for m in client.recv(left):
            if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1:
                return m, before
            if m.get_type() == "TIMESYNC" and m.tc1 == 0 and m.get_srcSystem() == 1:
                client.send(mavlink.MAVLink_timesync_message(1, m.ts1))
            before.append(m)
    return None, before


def _run_catching(app: SitlApp, out: list[BaseException]) -> None:
    try:
        app.run()
    except BaseException as exc:
        out.append(exc)


@contextlib.contextmanager
def lockstep_rig(app: SitlApp, off: Client) -> Iterator[tuple[threading.Thread, list[BaseException]]]:
    """``app`` run in a thread: yields (the thread, what its run raised); on leaving, however the
    body ends, the app is stopped, the thread joined (5 s at most) and the app and ``off`` closed."""
    errors: list[BaseException] = []
    th = threading.Thread(target=lambda: _run_catching(app, errors), daemon=True)
    th.start()
    try:
        yield th, errors
    finally:
        app.stop()
        th.join(timeout=5)
        app.close()
        off.close()


def test_holds_at_zero_until_a_client_heartbeat() -> None:
    with running_app(lockstep=True) as (app, off, _gcs):
        msgs = off.collect(1.3)
        types = {m.get_type() for _, m in msgs}
        assert "HEARTBEAT" in types, "heartbeats on the wall clock so that the client can find it"
        assert "ATTITUDE" not in types and app.t_us == 0
        off.heartbeat()
        att, _ = next_attitude(off)
        assert att is not None and att.time_boot_ms == 0


def test_the_hold_beacons_at_its_configured_wall_period() -> None:
    """A client that comes up a moment after the SITL is found within the hold's period, not
    PX4's 1 s: the hold is before t = 0, so no flight sees how often it beacons."""
    with running_app(lockstep=True, sitl=SitlConfig(lockstep_hold_heartbeat_s=0.05)) as (app, off, _gcs):
        msgs = off.collect(1.0)
        beats = [m for _, m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
        assert len(beats) >= 4, f"{len(beats)} HEARTBEATs in 1 s of hold at a 0.05 s period (1 Hz gives 1-2)"
        assert app.t_us == 0 and not [m for _, m in msgs if m.get_type() == "ATTITUDE"]


@pytest.mark.parametrize("bad", [0.0, -1.0, 61.0, float("nan")])
def test_a_hold_period_out_of_range_is_refused_with_its_key(bad: float) -> None:
    with pytest.raises(ValueError, match="lockstep_hold_heartbeat_s"):
        SitlConfig(lockstep_hold_heartbeat_s=bad)


def test_each_tick_waits_for_the_answer_to_its_attitude() -> None:
    with running_app(lockstep=True) as (app, off, _gcs):
        off.connect()
        att, before = next_attitude(off)
        k = att.time_boot_ms
        off.setpoint(0.0, time_boot_ms=k)
        att, before = next_attitude(off)
        assert att.time_boot_ms == k + 10
        off.setpoint(0.0, time_boot_ms=k + 10)
        att, before = next_attitude(off)
        assert att.time_boot_ms == k + 20  # the 50 Hz streams are due at this tick too
        # every other message of the tick came before ATTITUDE, in the same tick
        stamped = [m for m in before if hasattr(m, "time_boot_ms") and m.get_srcSystem() == 1]
        assert stamped and all(m.time_boot_ms == att.time_boot_ms for m in stamped)
        k = att.time_boot_ms
        # no answer: the SITL does not move on; it sends the same ATTITUDE again (lockstep_resend_s)
        again, between = next_attitude(off, 0.6)
        assert again is not None and again.time_boot_ms == k and app.t_us == k * 1000
        assert not [m for m in between if m.get_srcSystem() == 1], "the repeat is the ATTITUDE alone"
        off.setpoint(0.0, time_boot_ms=k - 10)  # an answer to an older tick does not count
        again, _ = next_attitude(off, 0.6)
        assert again is not None and again.time_boot_ms == k and app.t_us == k * 1000
        # what arrives before the answer acts at tick k
        off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        off.setpoint(0.0, time_boot_ms=k)
        att, before = next_attitude(off)
        assert att.time_boot_ms == k + 10
        acks = [m for m in before if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [mavlink.MAV_RESULT_ACCEPTED]
        assert app.state.arm_at_s == pytest.approx(k / 1000 + app.settings.arm_delay_s)


def test_a_silent_client_ends_the_run_with_a_clear_error() -> None:
    off = Client()
    shell = ShellConfig(
        link=LinkConfig(offboard_port=off.port, gcs_enabled=False, offboard_bind_port=0),
        sitl=SitlConfig(lockstep_timeout_s=0.5),
    )
    app = SitlApp(None, lockstep=True, shell=shell)
    with lockstep_rig(app, off) as (th, result):
        off.connect()
        th.join(timeout=5)
        assert not th.is_alive()
        assert len(result) == 1 and isinstance(result[0], LockstepTimeout)
        assert "time_boot_ms=0" in str(result[0]) and "SET_ATTITUDE_TARGET" in str(result[0])


def scripted_flight(
    out_dir: Path,
    seed: int = 3,
    netem: NetemConfig | None = None,
    deaf_at: Iterable[int] = (),
    mute_at: Iterable[int] = (),
    resend_s: float = 5.0,
    on_attitude: Callable[[SitlApp, int], None] | None = None,
    slow_at: Iterable[int] = (),
    signing_key: bytes | None = None,
) -> tuple[str, str]:
    """A lockstep run driven by a scripted client; returns (truth.csv, events.jsonl).

    The client answers every ATTITUDE it receives (a repeat with the same setpoint). It plays
    a lossy link outside the SITL on request: the first copy of an ATTITUDE in ``deaf_at`` is
    dropped unread, the answer to the first copy of one in ``mute_at`` is never sent; the
    answer to one in ``slow_at`` is sent 4 resend periods late (the repeats are answered too).
    With ``signing_key`` both sides sign, and the client checks every frame as the companion does
    (mavsign's guard): a refused frame is never seen.
    """
    off = Client()
    if signing_key is not None:
        guard = SigningGuard(signing_key)
        guard.attach(off.parser, sign_outgoing=False)
        guard.attach(off.mav, sign_outgoing=True)
    shell = ShellConfig(
        link=LinkConfig(
            offboard_port=off.port,
            gcs_enabled=False,
            offboard_bind_port=0,
            signing_key_hex=signing_key.hex() if signing_key is not None else "",
        ),
        sitl=SitlConfig(duration_s=4.0, lockstep_resend_s=resend_s),
        netem=netem or NetemConfig(),
    )
    app = SitlApp(None, lockstep=True, shell=shell, out_dir=out_dir, seed=seed)
    deaf, mute = set(deaf_at), set(mute_at)
    seen: set[int] = set()
    with lockstep_rig(app, off) as (th, errors):
        off.connect()
        while th.is_alive():
            att, _ = next_attitude(off, 0.5)
            if att is None:
                continue
            t_ms = att.time_boot_ms
            if t_ms in deaf:
                deaf.discard(t_ms)
                continue
            if on_attitude is not None:
                on_attitude(app, t_ms)
            first = t_ms not in seen
            seen.add(t_ms)
            if first and t_ms == 300:
                off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if first and t_ms == 1500:
                off.set_mode("OFFBOARD")
            if first and t_ms in mute:
                continue
            if first and t_ms in slow_at:
                time.sleep(4 * resend_s)
            thrust = 0.62 if 1500 <= t_ms < 3000 else 0.47
            off.setpoint(thrust, rates=(0.05 if 2500 <= t_ms < 2700 else 0.0, 0.0, 0.0), time_boot_ms=t_ms)
        th.join(timeout=10)
    assert not errors, errors
    return (out_dir / "truth.csv").read_text(), (out_dir / "events.jsonl").read_text()


def without_stop(events: str) -> list[str]:
    """The events but the STOP line (its traffic counters count the lossy link's repeats)."""
    return [line for line in events.splitlines() if '"kind":"STOP"' not in line]


def stop_event(events: str) -> dict:
    return json.loads(events.splitlines()[-1])


def test_two_lockstep_runs_give_identical_truth_logs(tmp_path: Path) -> None:
    truth1, events1 = scripted_flight(tmp_path / "a")
    truth2, events2 = scripted_flight(tmp_path / "b")
    rows = truth1.splitlines()
    assert len(rows) == 1 + 400  # header + 100 Hz for 4 s
    assert rows[0].split(",") == list(COLUMNS)
    assert all(len(r.split(",")) == len(COLUMNS) for r in rows[1:])
    assert [float(r.split(",")[0]) for r in rows[1:4]] == [0.0, 0.01, 0.02]
    assert truth1 == truth2
    assert events1 == events2
    kinds = [line.split('"kind":"')[1].split('"')[0] for line in events1.splitlines()]
    assert kinds[:2] == ["BOOT", "AUTH"] and "ARMED" in kinds and "LIFTOFF" in kinds and kinds[-1] == "STOP"
    assert ",OFFBOARD,1," in truth1
    # a different seed changes the sensor noise, hence the flight
    truth3, _ = scripted_flight(tmp_path / "c", seed=4)
    assert truth3 != truth1


def test_takeoff_hold_land_and_auto_disarm_over_the_wire(tmp_path: Path) -> None:
    """NAV_TAKEOFF (NaN altitude: MIS_TAKEOFF_ALT) -> Hold -> NAV_LAND -> landed -> auto-disarm."""
    nan = float("nan")
    with running_app(lockstep=True, out_dir=tmp_path) as (app, off, _gcs):
        off.connect()
        seen_landed: list[int] = []
        modes: list[int] = []
        acks: dict[int, list[int]] = {}
        t_ms = 0
        while t_ms < 20_000:
            att, before = next_attitude(off)
            assert att is not None
            t_ms = att.time_boot_ms
            for m in before:
                is_ext = m.get_type() == "EXTENDED_SYS_STATE" and m.get_srcSystem() == 1
                if is_ext and (not seen_landed or seen_landed[-1] != m.landed_state):
                    seen_landed.append(m.landed_state)
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
                    modes.append(m.custom_mode)
                if m.get_type() == "COMMAND_ACK":
                    acks.setdefault(m.command, []).append(m.result)
            if t_ms == 200:
                off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if t_ms == 1000:
                off.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan)
            if t_ms == 9000:  # PX4's takeoff: ramp (MPC_TKO_RAMP_T), hand-over at 0.8 m, Hold climbs on
                assert app.vehicle.p_ned_m[2] == pytest.approx(app.home_world_ned_m[2] - 2.5, abs=0.2)
                off.command(mavlink.MAV_CMD_NAV_LAND)
            off.setpoint(0.0, time_boot_ms=t_ms)
            if t_ms > 10000 and not app.state.armed:
                break
        assert not app.state.armed, "auto-disarmed after landing"
    assert acks[mavlink.MAV_CMD_NAV_TAKEOFF] == [mavlink.MAV_RESULT_ACCEPTED]
    assert acks[mavlink.MAV_CMD_NAV_LAND] == [mavlink.MAV_RESULT_ACCEPTED]
    on_ground, in_air, takeoff, landing = (
        mavlink.MAV_LANDED_STATE_ON_GROUND,
        mavlink.MAV_LANDED_STATE_IN_AIR,
        mavlink.MAV_LANDED_STATE_TAKEOFF,
        mavlink.MAV_LANDED_STATE_LANDING,
    )
    assert seen_landed[0] == on_ground and takeoff in seen_landed and in_air in seen_landed
    assert seen_landed[-2:] == [landing, on_ground]
    for custom in (0x02040000, 0x03040000, 0x06040000):  # TAKEOFF, LOITER (Hold), LAND
        assert custom in modes
    events = (tmp_path / "events.jsonl").read_text()
    assert '"kind":"TOUCHDOWN","surface":"ground"' in events and '"reason":"landing"' in events


def test_rtl_returns_home_and_lands() -> None:
    """AUTO.RTL (DO_SET_MODE with pymavlink's PX4 map) after an offboard excursion: climb to
    RTL_RETURN_ALT above home, fly home, land, auto-disarm."""
    with running_app(lockstep=True) as (app, off, _gcs):
        off.connect()
        home = app.home_world_ned_m
        t_ms, far, top = 0, 0.0, 0.0
        while t_ms < 60_000:
            att, _ = next_attitude(off)
            t_ms = att.time_boot_ms
            if t_ms == 200:
                off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if t_ms == 1500:
                off.set_mode("OFFBOARD")
            # climb, bank right for a moment, drift east, level out; then RTL
            roll_rate = 0.5 if 3000 <= t_ms < 3300 else (-0.5 if 4500 <= t_ms < 4800 else 0.0)
            off.setpoint(0.62 if 1500 <= t_ms < 5000 else 0.5, rates=(roll_rate, 0.0, 0.0), time_boot_ms=t_ms)
            if t_ms == 5000:
                off.set_mode("RTL")
            p = app.vehicle.p_ned_m
            far = max(far, abs(p[1] - home[1]))
            top = max(top, home[2] - p[2])
            if t_ms > 6000 and not app.state.armed:
                break
        assert not app.state.armed and app.state.mode.px4_name == "AUTO.RTL"
        p = app.vehicle.p_ned_m
        assert far > 1.0, "the excursion took it away from home"
        assert abs(p[0] - home[0]) < 0.6 and abs(p[1] - home[1]) < 0.6, "landed back home"
        assert top >= app.settings.RTL_RETURN_ALT - 0.3


def test_the_papers_torque_law_46_flies_offboard_rates_when_selected() -> None:
    from sitl.autopilot_config import AutopilotConfig, RateControllerKind
    from sitl.dynamics import tilt_rad

    with running_app(
        lockstep=True, autopilot=AutopilotConfig(rate_controller=RateControllerKind.PAPER46)
    ) as (
        app,
        off,
        _gcs,
    ):
        assert app.control.rate_ctl.law.value == "paper46"
        off.connect()
        z0, t_ms, max_tilt = app.vehicle.p_ned_m[2], 0, 0.0
        while t_ms < 4000:
            att, _ = next_attitude(off)
            t_ms = att.time_boot_ms
            if t_ms == 200:
                off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if t_ms == 1500:
                off.set_mode("OFFBOARD")
            # a level-attitude P on top of the rate loop, as a companion would close it
            rates = (-4.0 * att.roll, -4.0 * att.pitch, 0.0)
            off.setpoint(0.62 if t_ms >= 1500 else 0.3, rates=rates, time_boot_ms=t_ms)
            if t_ms > 1600:
                max_tilt = max(max_tilt, tilt_rad(app.vehicle.q))
        assert z0 - app.vehicle.p_ned_m[2] > 1.0
        assert max_tilt < 0.35  # (46) has no integral: the 0.2 N m disturbance leaves a rate error


def test_land_auth_follows_the_schedule_at_5_hz() -> None:
    """The platform (2/1) grants chi = 1 at t = 15 s (paper), as NAMED_VALUE_INT LAND_AUTH."""
    with running_app(lockstep=True) as (_app, off, _gcs):
        off.connect()
        auth: list[tuple[int, int]] = []
        t_ms = 0
        while t_ms < 16_000:
            att, before = next_attitude(off)
            t_ms = att.time_boot_ms
            auth += [(m.time_boot_ms, m.value) for m in before if m.get_type() == "NAMED_VALUE_INT"]
            off.setpoint(0.0, time_boot_ms=t_ms)
    times = [t for t, _ in auth]
    assert times == list(range(0, 16_001, 200))  # 5 Hz, on the sim clock
    assert {v for t, v in auth if t < 15_000} == {0} and {v for t, v in auth if t >= 15_000} == {1}


# ------------------------------------------------------------------ loss and delay (issue 8.2, 9.2)
def first_row_with(truth: str, needle: str) -> float:
    return next(float(r.split(",")[0]) for r in truth.splitlines()[1:] if needle in r)


def test_an_attitude_or_answer_lost_outside_the_sitl_is_resent_and_changes_nothing(tmp_path: Path) -> None:
    """A datagram lost on a relay: the SITL sends the unanswered ATTITUDE again after
    lockstep_resend_s of wall time, the client answers the repeat, and the flight is the same
    to the byte as without the loss (lost ATTITUDEs at 0.5 and 2.6 s, a lost answer at 0.8 s)."""
    truth0, events0 = scripted_flight(tmp_path / "clean", resend_s=0.2)
    truth1, events1 = scripted_flight(tmp_path / "lossy", deaf_at=(500, 2600), mute_at=(800,), resend_s=0.2)
    assert truth1 == truth0 and without_stop(events1) == without_stop(events0)
    # (on a loaded machine the client may also be slower than 0.2 s now and then: more resends)
    assert stop_event(events1)["lockstep_resends"] >= 3


def test_a_late_answer_and_the_answers_to_its_resends_act_once(tmp_path: Path) -> None:
    """The client is slow once (a loaded machine): the SITL resends, the client answers the
    original and each repeat; the repeats' answers are dropped whole and the flight is unchanged."""
    truth0, events0 = scripted_flight(tmp_path / "clean", resend_s=0.05)
    truth1, events1 = scripted_flight(tmp_path / "slow", slow_at=(700, 1500), resend_s=0.05)
    assert truth1 == truth0 and without_stop(events1) == without_stop(events0)
    stop = stop_event(events1)
    assert stop["lockstep_resends"] >= 4 and stop["duplicate_answers"] == stop["lockstep_resends"]


def test_a_resend_past_the_latency_does_not_make_the_signed_stream_behind_it_stale(tmp_path: Path) -> None:
    """Signed, 50 ms of latency, the client slow once: the resend goes out past the datagrams the
    latency still holds, signed as a stream of its own, so theirs stay fresh and the run goes back
    to one pass per tick. (Signed in the held stream, the resend's newer timestamp made the client
    refuse every held frame: each tick then waited for its own resend, for the rest of the run.)"""
    key = bytes(range(32))
    late = NetemConfig(latency_s=0.05)
    truth0, events0 = scripted_flight(tmp_path / "clean", netem=late, resend_s=0.05, signing_key=key)
    truth1, events1 = scripted_flight(
        tmp_path / "slow", netem=late, resend_s=0.05, slow_at=(700,), signing_key=key
    )
    assert truth1 == truth0 and len(truth1.splitlines()) == 1 + 400
    assert without_stop(events1) == without_stop(events0)
    resends = stop_event(events1)["lockstep_resends"]
    assert 1 <= resends <= 20, f"{resends} resends: the ticks after the slow one waited for theirs"


IMPAIRED = NetemConfig(
    latency_s=0.05, jitter_s=0.01, loss_probability=0.05, duplicate_probability=0.02, reorder_probability=0.02
)


def test_a_lockstep_run_with_loss_and_latency_finishes_and_is_reproducible(tmp_path: Path) -> None:
    truth1, events1 = scripted_flight(tmp_path / "a", netem=IMPAIRED)
    truth2, events2 = scripted_flight(tmp_path / "b", netem=IMPAIRED)
    assert truth1 == truth2 and without_stop(events1) == without_stop(events2)
    assert len(truth1.splitlines()) == 1 + 400, "never stalled: every tick to duration_s"
    netem = stop_event(events1)["netem"]
    for direction in ("offboard_out", "offboard_in"):
        c = netem[direction]
        assert c["lost"] > 0 and c["duplicated"] > 0, c
    assert stop_event(events1)["lockstep_resends"] == 0, "loss inside the SITL is never waited for"
    truth3, _ = scripted_flight(tmp_path / "c", netem=IMPAIRED, seed=4)
    assert truth3 != truth1, "another seed: other noise and other fates"


def test_with_latency_the_sitl_runs_ahead_and_a_command_takes_the_round_trip(tmp_path: Path) -> None:
    """50 ms one way: ATTITUDE k reaches the client when the SITL is at k + 50 ms (waiting for
    its answer there), and what the client sends on it acts 100 ms after k."""
    ahead: list[int] = []
    truth_l, _ = scripted_flight(
        tmp_path / "late",
        netem=NetemConfig(latency_s=0.05),
        on_attitude=lambda app, k: ahead.append(app.t_us - k * 1000),
    )
    truth_0, _ = scripted_flight(tmp_path / "now")
    assert ahead and set(ahead) == {50_000}
    t0 = first_row_with(truth_0, ",OFFBOARD,")
    assert first_row_with(truth_l, ",OFFBOARD,") == pytest.approx(t0 + 0.1)
    truth_l2, _ = scripted_flight(tmp_path / "late2", netem=NetemConfig(latency_s=0.05))
    assert truth_l2 == truth_l


def test_over_an_impaired_link_a_tick_whose_last_datagram_is_not_an_awaited_attitude_waits_for_a_barrier(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """50 ms of latency, every datagram duplicated: ticks 0-40 ms send nothing on the offboard link
    and wait for nothing; from 50 ms each tick's last datagram is the copy of an ATTITUDE, not
    awaited, so the tick ends with a barrier (a TIMESYNC request, docs/CONTRACTS.md "Lockstep")
    and waits for its answer as well as for the ATTITUDE's. A barrier not answered is sent again
    with a new token after lockstep_resend_s, the SITL staying put; an answer to the earlier token
    passes nothing. An ATTITUDE still unanswered when the barrier after it is answered is sent
    again at once, not on the wall clock."""
    off = Client()
    shell = ShellConfig(
        link=LinkConfig(offboard_port=off.port, gcs_enabled=False, offboard_bind_port=0),
        sitl=SitlConfig(duration_s=0.2, lockstep_resend_s=1.0),
        netem=NetemConfig(latency_s=0.05, duplicate_probability=1.0),
    )
    app = SitlApp(None, lockstep=True, shell=shell, out_dir=tmp_path)

    def next_barrier(timeout: float = 2.0) -> mavlink.MAVLink_message | None:
        return off.wait(lambda m: m.get_type() == "TIMESYNC" and m.get_srcSystem() == 1, timeout)

    caplog.set_level(logging.INFO, logger="sitl")
    with lockstep_rig(app, off) as (th, errors):
        off.connect()
        first = next_barrier()
        assert first is not None and (first.tc1, first.ts1) == (0, 50_000_000) and app.t_us == 50_000
        off.setpoint(0.0, time_boot_ms=0)  # ATTITUDE 0 answered; the barrier not yet
        again = next_barrier()
        assert again is not None and again.ts1 > first.ts1 and app.t_us == 50_000, "a new token"
        off.send(mavlink.MAVLink_timesync_message(1, first.ts1))  # the answer to the first: too late
        assert next_barrier(0.1) is None and app.t_us == 50_000
        off.send(mavlink.MAVLink_timesync_message(1, again.ts1))
        tick = next_barrier()  # ATTITUDE 10 (both copies) before it, not answered
        assert tick is not None and tick.ts1 == 60_000_000 and app.t_us == 60_000
        off.send(mavlink.MAVLink_timesync_message(1, tick.ts1))
        resent, before = next_attitude(off)
        assert resent is not None and resent.time_boot_ms == 10 and before == [] and app.t_us == 60_000
        off.setpoint(0.0, time_boot_ms=10)
        while th.is_alive():
            att, _ = next_attitude(off, 0.5)  # answers the barriers as they come
            if att is not None:
                off.setpoint(0.0, time_boot_ms=att.time_boot_ms)
        th.join(timeout=5)
    assert not errors, errors
    stop = stop_event((tmp_path / "events.jsonl").read_text())
    # (on a loaded machine the client may be slower than lockstep_resend_s now and then: more resends)
    assert stop["barrier_resends"] >= 1 and stop["lockstep_resends"] >= 1
    assert [r for r in caplog.records if "time_boot_ms=10 when the barrier's answer came" in r.getMessage()]
    assert stop["duplicate_answers"] > 0, "the answers to the copies, dropped"
    assert not [k for k in stop["bad_input"] if "TIMESYNC" in k], "barrier answers are never handled"
