"""The ``[sensors]`` fault keys (issue 9): GPS outages of the vehicle and the platform, and
rangefinder glitches; bound and checked like every key, and acting only where they say."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from missionfile import MissionFileError, loads
from sitl.autopilot_config import AutopilotConfig
from sitl.config import PhysicsConfig, PlatformConfig, RangeGlitch, SensorConfig, Trajectory, load_physics
from sitl.dynamics import initial_state
from sitl.flightcontrol import FlightControl
from sitl.params import make_store, sitl_param_specs
from sitl.platform import platform_state
from sitl.platform_system import PlatformSchedule, PlatformSystem, platform_messages
from sitl.sensors import RangeSample, glitch_range, in_outage, rangefinder
from sitl.telemetry import NO_FIX, LocalGeodetic, gps_raw_int
from sitl.world import Surface, make_world

pytestmark = pytest.mark.timeout(60)


# ------------------------------------------------------------------------------ binding
def test_the_fault_keys_bind_from_the_sensors_table():
    cfg = load_physics(
        loads(
            "[sensors]\ngps_outages_s = [[8.0, 13.0], [20, 21.5]]\nplatform_gps_outages_s = [[9.0, 10.0]]\n"
            'range_glitch_probability = 0.05\nrange_glitch_kinds = ["spike", "zero"]\n'
        )
    ).sensors
    assert cfg.gps_outages_s == ((8.0, 13.0), (20.0, 21.5))
    assert cfg.platform_gps_outages_s == ((9.0, 10.0),)
    assert cfg.range_glitch_probability == 0.05
    assert cfg.range_glitch_kinds == (RangeGlitch.SPIKE, RangeGlitch.ZERO)


def test_without_them_there_are_no_faults():
    cfg = SensorConfig()
    assert cfg.gps_outages_s == cfg.platform_gps_outages_s == () and cfg.range_glitch_probability == 0.0


@pytest.mark.parametrize(
    ("text", "key", "reason"),
    [
        ("gps_outages_s = [[13.0, 8.0]]", "[sensors]", "gps_outages_s[0] must be [start_s, end_s] with end_s > start_s"),
        ("gps_outages_s = [[5.0, 9.0], [8.0, 10.0]]", "[sensors]", "gps_outages_s must be sorted and not overlap"),
        ("gps_outages_s = [[-1.0, 2.0]]", "[sensors]", "gps_outages_s[0] start_s must be >= 0"),
        ("gps_outages_s = [[1.0]]", "[sensors] gps_outages_s[0]", "must have 2 elements"),
        ("platform_gps_outages_s = [[3.0, 3.0]]", "[sensors]", "platform_gps_outages_s[0] must be"),
        ("range_glitch_probability = 1.5", "[sensors]", "range_glitch_probability must be in [0, 1]"),
        ('range_glitch_kinds = ["spike", "noise"]', "[sensors] range_glitch_kinds[1]", "must be one of"),
        ("range_glitch_kinds = []", "[sensors]", "range_glitch_kinds must name at least one"),
    ],
)  # fmt: skip
def test_bad_fault_values_name_the_file_the_key_and_the_reason(text, key, reason):
    with pytest.raises(MissionFileError) as info:
        load_physics(loads(f"[sensors]\n{text}\n", "bad.toml"))
    assert str(info.value).startswith(f"bad.toml: {key}")
    assert reason in str(info.value)


def test_an_outage_window_includes_its_start_and_excludes_its_end():
    windows = ((1.0, 2.0), (5.0, 6.5))
    assert [in_outage(windows, t) for t in (0.99, 1.0, 1.5, 1.999, 2.0, 5.0, 6.49, 6.5)] == [
        False, True, True, True, False, True, True, False,
    ]  # fmt: skip
    assert not in_outage((), 1.0)


# ------------------------------------------------------------------------ range glitches
SAMPLE = RangeSample(distance_m=2.5, valid=True, surface=Surface.DECK, true_distance_m=2.5)


def test_without_a_probability_the_reading_is_untouched_and_nothing_is_drawn():
    rng = np.random.default_rng(4)
    state = rng.bit_generator.state
    assert glitch_range(SAMPLE, rng, SensorConfig()) is SAMPLE
    assert rng.bit_generator.state == state


def test_glitches_come_at_their_probability_in_equal_shares_of_their_kinds():
    cfg = SensorConfig(range_glitch_probability=0.2)
    rng = np.random.default_rng(1)
    n = 30000
    out = [glitch_range(SAMPLE, rng, cfg) for _ in range(n)]
    glitched = [s for s in out if s.glitch is not None]
    p, sd = 0.2, math.sqrt(0.2 * 0.8 / n)  # binomial share and its standard error
    assert abs(len(glitched) / n - p) < 4 * sd
    for kind in RangeGlitch:
        share = sum(s.glitch is kind for s in glitched) / len(glitched)
        assert abs(share - 1 / 3) < 4 * math.sqrt((1 / 3) * (2 / 3) / len(glitched))
    assert all(s == SAMPLE for s in out if s.glitch is None)
    assert all(s.valid and s.true_distance_m == 2.5 for s in glitched)  # the sensor believes them
    assert {s.distance_m for s in glitched if s.glitch is RangeGlitch.ZERO} == {0.0}
    assert {s.distance_m for s in glitched if s.glitch is RangeGlitch.MAX} == {cfg.range_max_m}
    spikes = np.array([s.distance_m for s in glitched if s.glitch is RangeGlitch.SPIKE])
    lo, hi = cfg.range_min_m, cfg.range_max_m  # uniform on [lo, hi]: mean and sd of the uniform law
    assert spikes.min() >= lo and spikes.max() <= hi
    assert abs(spikes.mean() - (lo + hi) / 2) < 4 * (hi - lo) / math.sqrt(12 * len(spikes))
    assert abs(spikes.std() - (hi - lo) / math.sqrt(12)) < 0.05 * (hi - lo) / math.sqrt(12)


def test_only_the_configured_kinds_occur():
    cfg = SensorConfig(range_glitch_probability=1.0, range_glitch_kinds=(RangeGlitch.MAX,))
    rng = np.random.default_rng(2)
    assert {glitch_range(SAMPLE, rng, cfg).distance_m for _ in range(200)} == {40.0}


def test_a_glitch_replaces_an_out_of_range_reading_too():
    world = make_world(PhysicsConfig(platform=PlatformConfig(trajectory=Trajectory.LINE, speed_m_s=0.0)))
    plat = platform_state(world.cfg.platform, 0.0)
    cfg = SensorConfig(range_glitch_probability=1.0, range_glitch_kinds=(RangeGlitch.ZERO,))
    far = rangefinder(world, (0.0, 0.0, -100.0), (1.0, 0.0, 0.0, 0.0), plat, np.random.default_rng(1), cfg)
    assert not far.valid
    g = glitch_range(far, np.random.default_rng(1), cfg)
    assert g.valid and g.distance_m == 0.0 and g.glitch is RangeGlitch.ZERO


# ------------------------------------------------------------- the autopilot's estimate
def _control(sensors: SensorConfig) -> FlightControl:
    physics = PhysicsConfig(sensors=sensors)
    cfg = AutopilotConfig()
    return FlightControl(physics, cfg, make_store(sitl_param_specs(cfg, physics)), seed=1)


def _estimates(sensors: SensorConfig, seconds: float = 3.0) -> tuple[list, FlightControl]:
    fc = _control(sensors)
    rng = np.random.default_rng([1, 1])
    vehicle = initial_state(fc.physics.vehicle)
    return [fc.estimate(k * 10_000, vehicle, None, rng) for k in range(round(seconds * 100))], fc


def test_in_a_gps_outage_there_is_no_fix_and_the_last_error_is_held():
    base, _ = _estimates(SensorConfig(gps_sigma_m=0.5))
    out, fc = _estimates(SensorConfig(gps_sigma_m=0.5, gps_outages_s=((1.0, 2.0),)))
    in_window = [e for e in out if 1.0 <= e.t_us / 1e6 < 2.0]
    assert in_window and not any(e.gps_fix for e in in_window)
    assert all(e.gps_fix for e in out if not 1.0 <= e.t_us / 1e6 < 2.0)
    held = out[99].p_local_ned_m  # the estimate at 0.99 s: the fix of 0.9 s
    assert all(e.p_local_ned_m == held for e in in_window)  # the vehicle stands still: the error held
    assert len({e.p_local_ned_m for e in base[100:200]}) == 10  # without the outage: a new fix each 0.1 s
    assert fc.gps_fixes_lost == 10  # 10 Hz for 1 s
    # after it, the fixes are those of the flight without the outage (the noise was drawn all along)
    assert [e.p_local_ned_m for e in out[200:]] == [e.p_local_ned_m for e in base[200:]]
    assert [e.euler_rad for e in out] == [e.euler_rad for e in base]


def test_range_glitches_draw_from_their_own_stream():
    base, _ = _estimates(SensorConfig())
    glitchy, fc = _estimates(SensorConfig(range_glitch_probability=0.3))
    assert [e.euler_rad for e in glitchy] == [e.euler_rad for e in base]  # the other noise unchanged
    assert [e.p_local_ned_m for e in glitchy] == [e.p_local_ned_m for e in base]
    n_readings = 3.0 * 20  # 20 Hz for 3 s
    assert 0 < sum(fc.range_glitches.values()) < n_readings
    assert set(fc.range_glitches) <= {g.value for g in RangeGlitch}
    changed = sum(a.range_m != b.range_m for a, b in zip(glitchy, base))
    assert changed > 0


def test_gps_raw_int_without_a_fix_says_so():
    from tests.sitl.test_telemetry import frame

    msg = gps_raw_int(frame(gps=NO_FIX))
    assert (
        msg.fix_type == mavlink.GPS_FIX_TYPE_NO_FIX
        and msg.satellites_visible == 0
        and msg.lat == msg.lon == 0
    )


# ----------------------------------------------------------------------------- platform
GEO = LocalGeodetic(47.397742, 8.545594, 488.0)


def test_the_platform_sends_no_gps_in_its_outage_but_the_rest_as_ever():
    cfg = PlatformConfig()
    plat = platform_state(cfg, 0.0)
    _, msgs = platform_messages(PlatformSchedule(), 0, plat, cfg, None, GEO, gps_fix=False)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "NAMED_VALUE_INT"]
    _, msgs = platform_messages(PlatformSchedule(), 0, plat, cfg, None, GEO)
    assert "GLOBAL_POSITION_INT" in [m.get_type() for m in msgs]


def test_the_platform_gps_after_its_outage_is_as_without_it():
    class _World:
        def __init__(self, t_s: float) -> None:
            self.platform = platform_state(PlatformConfig(), t_s)

    def fly(sensors: SensorConfig) -> tuple[list, PlatformSystem]:
        ps = PlatformSystem(PlatformConfig(), sensors, GEO, seed=1)
        out = []
        for k in range(300):
            t_s = k / 100
            out += [
                (t_s, m.lat, m.lon)
                for m in ps.on_tick(t_s, _World(t_s))
                if m.get_type() == "GLOBAL_POSITION_INT"
            ]
        return out, ps

    base, _ = fly(SensorConfig())
    out, ps = fly(SensorConfig(platform_gps_outages_s=((1.0, 2.0),)))
    assert [t for t, *_ in out] == [t for t, *_ in base if not 1.0 <= t < 2.0]
    assert ps.gps_fixes_lost == 10
    assert [x for x in out if x[0] >= 2.0] == [x for x in base if x[0] >= 2.0]


# --------------------------------------------------------------------------- on the wire
def test_in_an_outage_the_wire_carries_no_global_position_and_a_no_fix_gps():
    """A lockstep SITL over real UDP, GPS out from 0.5 to 1.0 s: GLOBAL_POSITION_INT stops (also
    on request), GPS_RAW_INT says NO_FIX, and both come back after it."""
    import threading

    from sitl.app import SitlApp
    from sitl.autopilot_config import LinkConfig, ShellConfig
    from tests.sitl.test_lockstep import next_attitude
    from tests.sitl.test_protocol_udp import Client

    off = Client()
    shell = ShellConfig(link=LinkConfig(offboard_port=off.port, gcs_enabled=False, offboard_bind_port=0))
    physics = PhysicsConfig(sensors=SensorConfig(gps_outages_s=((0.5, 1.0),)))
    app = SitlApp(None, lockstep=True, shell=shell, physics=physics)
    th = threading.Thread(target=app.run, daemon=True)
    th.start()
    seen: list = []
    try:
        off.connect()
        while True:
            att, before = next_attitude(off)
            assert att is not None
            seen += before
            if att.time_boot_ms == 700:
                off.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
            off.setpoint(0.0, time_boot_ms=att.time_boot_ms)
            if att.time_boot_ms >= 1500:
                break
    finally:
        app.stop()
        th.join(timeout=5)
        app.close()
        off.close()
    gpi = [m.time_boot_ms for m in seen if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1]
    assert gpi and not [t for t in gpi if 500 <= t < 1000] and max(gpi) >= 1000 and min(gpi) < 500
    raw = [(m.time_usec // 1000, m.fix_type) for m in seen if m.get_type() == "GPS_RAW_INT"]
    assert {f for t, f in raw if 500 <= t < 1000} == {mavlink.GPS_FIX_TYPE_NO_FIX}
    assert {f for t, f in raw if not 500 <= t < 1000} == {mavlink.GPS_FIX_TYPE_3D_FIX}
    acks = [
        m.result
        for m in seen
        if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
    ]
    assert acks == [mavlink.MAV_RESULT_DENIED]
