"""The vision front end's stages, each alone (issue 13): the time-series helper behind every
history, the exposure attitude (fixed mount, gimbal), the rangefinder height, the height chosen
for (6), (6) itself, the report and the fix; the shell's routing per message type; and a
scripted stream whose every report and fix is pinned to the code before the split.
"""

from __future__ import annotations

import hashlib
import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.mathutil import rotation_zyx
from companion.measurements import VisionFix, relative_from_image
from companion.vision import (
    R_BODY_CAM_NOMINAL,
    Detection,
    ExposureAttitude,
    HeightSource,
    Mount,
    TimeSeries,
    VisionFrontEnd,
    VisionReport,
    _Pending,
    attitude_at,
    body_to_camera_rotation,
    choose_height,
    detect_tracked,
    diagonal_centre,
    eq6_relative,
    fix_of,
    fixed_exposure_attitude,
    gimbal_camera_at,
    gimbal_exposure_attitude,
    matrix_of_quat,
    normalised,
    pnp_pose,
    vertical_range_at,
)
from companion.vision_config import CameraIntrinsics, FixSource, VisionConfig

pytestmark = pytest.mark.timeout(120)

CFG = VisionConfig()
K = CameraIntrinsics(320.0, 320.0, 319.5, 239.5, 640, 480)


def r_of(euler):
    return np.array(rotation_zyx(*euler)).reshape(3, 3)


def series(*samples) -> TimeSeries:
    s = TimeSeries()
    for t_s, v in samples:
        s.add(t_s, v)
    return s


# ---------------------------------------------------------------------------- TimeSeries
def test_samples_are_kept_in_time_order():
    s = series((1.0, "a"), (1.1, "b"))
    assert s.t_s == [1.0, 1.1] and s.values == ["a", "b"] and s.last_t_s == 1.1


def test_a_sample_at_the_last_time_replaces_it():
    s = series((1.0, "a"), (1.1, "b"), (1.1, "c"))
    assert s.t_s == [1.0, 1.1] and s.values == ["a", "c"]


def test_a_sample_before_the_last_is_a_clock_restart_and_starts_afresh():
    s = series((5.0, "a"), (5.1, "b"), (0.2, "c"))
    assert s.t_s == [0.2] and s.values == ["c"]


def test_the_oldest_half_is_dropped_at_twice_the_kept_length():
    s = TimeSeries(keep=3)
    for i in range(7):
        s.add(float(i), i)
    assert s.t_s == [3.0, 4.0, 5.0, 6.0] and s.values == [3, 4, 5, 6]


def test_an_empty_series_has_no_last_time_and_brackets_nothing():
    s = TimeSeries()
    assert s.last_t_s is None and s.bracket(1.0) is None and s.around(1.0) == []
    assert s.nearest(1.0, 10.0) is None


def test_bracket_at_a_sample_is_that_sample_twice():
    s = series((1.0, 0), (1.1, 1), (1.2, 2))
    assert s.bracket(1.0) == (0, 0) and s.bracket(1.1) == (1, 1) and s.bracket(1.2) == (2, 2)


def test_bracket_between_samples_is_the_pair_around():
    s = series((1.0, 0), (1.1, 1), (1.2, 2))
    assert s.bracket(1.05) == (0, 1) and s.bracket(1.15) == (1, 2)


def test_bracket_waits_for_a_later_sample():
    """After the newest sample (or before the oldest) there is no bracket: a value at t is
    never extrapolated, the caller waits for the first sample at or after t."""
    s = series((1.0, 0), (1.1, 1))
    assert s.bracket(1.1000001) is None and s.bracket(0.999) is None
    s.add(1.2, 2)
    assert s.bracket(1.1000001) == (1, 2)


def lerp(t0, v0, t1, v1, t):
    return v1 if t1 <= t0 else v0 + (t - t0) / (t1 - t0) * (v1 - v0)


def test_interpolated_at_a_sample_is_its_value_and_between_is_the_interpolation():
    s = series((1.0, 10.0), (1.1, 20.0))
    assert s.interpolated(1.0, 1.0, lerp) == 10.0 and s.interpolated(1.1, 1.0, lerp) == 20.0
    assert s.interpolated(1.025, 1.0, lerp) == pytest.approx(12.5, abs=1e-12)


def test_interpolated_refuses_beyond_the_newest_sample_and_across_a_wide_gap():
    s = series((1.0, 10.0), (1.25, 20.0))  # times exact in binary: the gap is 0.25 s exactly
    assert s.interpolated(1.3, 1.0, lerp) is None  # wait for a later sample
    assert s.interpolated(1.125, 0.2, lerp) is None  # the 0.25 s gap is wider than 0.2 s
    assert s.interpolated(1.125, 0.25, lerp) == 15.0  # a gap of max_gap_s itself is fine


def test_around_is_the_sample_at_t_or_its_neighbours():
    s = series((1.0, 0), (1.1, 1), (1.2, 2))
    assert s.around(1.1) == [1] and s.around(1.15) == [1, 2]
    assert s.around(0.5) == [0] and s.around(2.0) == [2]


def test_nearest_takes_the_closer_sample_the_earlier_on_a_tie_within_the_age():
    s = series((1.0, "a"), (1.25, "b"))
    assert s.nearest(1.2, 0.125) == "b" and s.nearest(1.05, 0.125) == "a"
    assert s.nearest(1.125, 0.125) == "a"  # both 0.125 s away
    assert s.nearest(1.5, 0.125) is None and s.nearest(1.5, 0.25) == "b"


# ---------------------------------------------------------------------------- detection
class FakeDetector:
    """Records where it was asked to look; finds the pad only in the whole frame."""

    def __init__(self, found):
        self.found, self.windows = found, []

    def detect(self, image, window=None):
        self.windows.append(window)
        return self.found if window is None else None


def test_the_pad_is_looked_for_near_the_last_marker_then_in_the_whole_frame():
    image = np.zeros((480, 640), np.uint8)
    corners = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])
    det = Detection(0, 1.4, corners, 40.0)
    fake = FakeDetector(det)
    assert detect_tracked(fake, image, 1.1, (1.0, corners)) is det
    assert fake.windows == [(252, 152, 389, 289), None]  # the window (48 px each way), then all


def test_an_old_or_missing_track_searches_the_whole_frame_at_once():
    image = np.zeros((480, 640), np.uint8)
    corners = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])
    for track in (None, (0.5, corners), (1.2, corners)):  # none, 0.5 s old, from a later frame
        fake = FakeDetector(None)
        assert detect_tracked(fake, image, 1.0, track) is None
        assert fake.windows == [None]


# ---------------------------------------------------------------------------- exposure attitude
def test_the_attitude_at_the_exposure_unwraps_the_yaw_and_waits_for_a_later_sample():
    att = series((1.0, (0.1, 0.0, 3.1)), (1.01, (0.2, 0.0, -3.1)))
    e = attitude_at(att, 1.005, 0.1)
    assert e is not None and e[0] == pytest.approx(0.15) and abs(e[2]) == pytest.approx(math.pi)
    assert attitude_at(att, 1.011, 0.1) is None


def test_a_fixed_camera_turns_with_the_body_and_is_evaluated_in_its_mount():
    euler = (0.1, -0.2, 0.3)
    r_body_cam = body_to_camera_rotation((2.0, -3.0, 1.0))
    att = fixed_exposure_attitude(euler, r_of(euler), r_body_cam)
    assert np.allclose(att.r_ned_cam, r_of(euler) @ r_body_cam, atol=1e-15)
    assert att.euler_eq6_rad == euler and att.r_body_cam_eq6 is r_body_cam


def test_a_camera_held_down_by_the_gimbal_is_evaluated_as_a_level_body_in_the_nominal_mount():
    euler = (0.4, -0.3, 1.0)
    held_down = r_of((0.0, 0.0, 1.0)) @ R_BODY_CAM_NOMINAL
    att = gimbal_exposure_attitude(euler, r_of(euler), held_down)
    assert att.euler_rad == euler  # the body's, for the logs and the relative yaw
    assert att.euler_eq6_rad == pytest.approx((0.0, 0.0, 1.0), abs=1e-12)
    assert att.r_body_cam_eq6 is R_BODY_CAM_NOMINAL


def test_the_gimbal_camera_is_interpolated_between_statuses_and_waits_for_a_later_one():
    from companion.vision import GimbalSample

    q0 = (1.0, 0.0, 0.0, 0.0)
    q1 = (math.cos(0.05), 0.0, math.sin(0.05), 0.0)  # pitched 0.1 rad
    g = series((1.0, GimbalSample(q0, 0.0)), (1.02, GimbalSample(q1, 0.0)))
    mid = gimbal_camera_at(g, 1.01, 0.0, 0.1)
    want = matrix_of_quat((math.cos(0.025), 0.0, math.sin(0.025), 0.0))
    assert mid is not None and np.allclose(mid[:, 2], want[:, 0], atol=1e-9)  # the optical axis
    assert gimbal_camera_at(g, 1.03, 0.0, 0.1) is None


# ---------------------------------------------------------------------------- rangefinder height
LEVEL = series(*((1.0 + 0.01 * i, (0.0, 0.0, 0.0)) for i in range(31)))


def test_the_range_is_levelled_at_its_own_attitude():
    """h = r cos(phi) cos(theta) (docs/PAPER-MAP.md D16), phi and theta at the range sample."""
    att = series((1.0, (0.3, -0.2, 0.0)), (1.2, (0.3, -0.2, 0.0)))
    rng = series((1.1, 4.0))
    h = vertical_range_at(rng, att, TimeSeries(), 1.1, CFG)
    assert h == pytest.approx(4.0 * math.cos(0.3) * math.cos(0.2), abs=1e-12)


def test_two_samples_on_the_same_surface_are_interpolated_to_the_exposure():
    rng = series((1.0, 4.0), (1.1, 3.8))
    assert vertical_range_at(rng, LEVEL, TimeSeries(), 1.025, CFG) == pytest.approx(3.95)


def test_across_the_deck_edge_the_nearest_sample_is_carried_by_the_vertical_speed():
    """4.0 m then 5.5 m: deck then ground, not interpolated; the nearer one, moved by vz."""
    rng = series((1.0, 4.0), (1.1, 5.5))
    vz = series((1.01, 0.5), (1.03, 0.6))
    h = vertical_range_at(rng, LEVEL, vz, 1.03, CFG)
    assert h == pytest.approx(4.0 - 0.6 * 0.03)


def test_a_lone_sample_without_vertical_speed_is_used_as_it_is():
    rng = series((1.0, 4.0))
    assert vertical_range_at(rng, LEVEL, TimeSeries(), 1.05, CFG) == 4.0


def test_out_of_range_and_too_old_samples_give_no_height():
    assert vertical_range_at(series((1.0, None)), LEVEL, TimeSeries(), 1.0, CFG) is None
    old = CFG.range_max_age_s + 0.01
    assert vertical_range_at(series((1.0, 4.0)), LEVEL, TimeSeries(), 1.0 + old, CFG) is None
    assert vertical_range_at(TimeSeries(), LEVEL, TimeSeries(), 1.0, CFG) is None


# ---------------------------------------------------------------------------- the height for (6)
def test_the_fused_height_is_between_the_range_and_pnp():
    h = choose_height(4.0, 4.1, 0.09, CFG)
    assert h.source is HeightSource.RANGE_DECK and h.h_range_m == 4.0
    assert h.h_body_m == pytest.approx(4.05)  # equal sigmas: the mean


def test_a_range_to_the_ground_is_taken_less_the_deck_height():
    h = choose_height(5.5, 4.0, 0.05, VisionConfig(fix_source=FixSource.EQ6_RANGE))
    assert h.source is HeightSource.RANGE_GROUND and h.h_range_m == 4.0 and h.h_body_m == 4.0


def test_without_a_usable_range_eq6_takes_pnp_and_eq6_range_has_none():
    for h_vertical in (None, 9.0):  # none, or one PnP contradicts
        h = choose_height(h_vertical, 4.0, 0.05, CFG)
        assert h.source is HeightSource.PNP and h.h_range_m is None and h.h_body_m == 4.0
        strict = choose_height(h_vertical, 4.0, 0.05, VisionConfig(fix_source=FixSource.EQ6_RANGE))
        assert strict.h_body_m is None


# ---------------------------------------------------------------------------- (6)
def level_fixed(euler=(0.0, 0.0, 0.0)):
    return fixed_exposure_attitude(euler, r_of(euler), R_BODY_CAM_NOMINAL)


def test_eq6_is_the_ray_scaled_to_the_height_plus_the_camera_offset():
    xy = np.array([0.1, -0.05])
    att = level_fixed((0.1, 0.05, 0.4))
    corners = xy + 0.05 * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    offset = np.array([0.01, 0.02, -0.03])
    out = eq6_relative(xy, corners, 3.0, att, offset, 0.5)
    assert out.uv == pytest.approx((-0.05 * -1.0, 0.1))  # (u, v) = (-y, x) in the nominal mount
    rel = relative_from_image(out.uv[0], out.uv[1], 3.0, att.euler_eq6_rad)
    assert out.p_ned_m == pytest.approx(tuple(np.asarray(rel) + offset), abs=1e-12)
    assert out.yaw_rad is not None and out.h_uv > 0.5


def test_eq6_is_refused_without_height_or_on_a_shallow_ray():
    xy, corners = np.zeros(2), np.zeros((4, 2))
    no_height = eq6_relative(xy, corners, 0.0, level_fixed(), np.zeros(3), 0.5)
    assert no_height.p_ned_m is None and math.isnan(no_height.h_uv)
    shallow = eq6_relative(xy, corners, 3.0, level_fixed((1.2, 0.0, 0.0)), np.zeros(3), 0.5)
    assert shallow.p_ned_m is None and shallow.h_uv == pytest.approx(math.cos(1.2))


# ---------------------------------------------------------------------------- the fix
def report(**kw) -> VisionReport:
    base = dict(
        t_s=1.0,
        seq=1,
        marker_id=0,
        centre_px=(0.0, 0.0),
        uv=(0.0, 0.0),
        h_uv=1.0,
        h_m=3.0,
        h_source=HeightSource.RANGE_DECK,
        h_range_m=3.0,
        h_pnp_m=3.0,
        euler_rad=(0.0, 0.0, 3.0),
        p_eq6_ned_m=(1.0, 2.0, 3.0),
        yaw_eq6_rad=-3.0,
        p_pnp_ned_m=(1.1, 2.1, 3.1),
        yaw_pnp_rad=-2.9,
    )
    base.update(kw)
    return VisionReport(**base)


def test_the_fix_is_eq6_with_the_pad_yaw_relative_to_the_body():
    fix = fix_of(report(), FixSource.EQ6)
    assert fix is not None and fix.p_rel_ned_m == (1.0, 2.0, 3.0)
    assert fix.yaw_rel_rad == pytest.approx(2 * math.pi - 6.0)  # wrapped into (-pi, pi]


def test_a_refused_eq6_gives_no_fix_and_pnp_gives_the_marker_pose():
    assert fix_of(report(p_eq6_ned_m=None, yaw_eq6_rad=None), FixSource.EQ6) is None
    assert fix_of(report(yaw_eq6_rad=None), FixSource.EQ6) == VisionFix(1.0, (1.0, 2.0, 3.0), None)
    pnp = fix_of(report(p_eq6_ned_m=None), FixSource.PNP)
    assert pnp is not None and pnp.p_rel_ned_m == (1.1, 2.1, 3.1)


# ---------------------------------------------------------------------------- the shell
PARSER = mavlink.MAVLink(None)
MAVS: dict[int, mavlink.MAVLink] = {}


def wire(fe: VisionFrontEnd, msg, comp: int = 1) -> list[VisionFix]:
    """Pack as (1, comp), parse, feed: the fixes that came out."""
    mav = MAVS.setdefault(comp, mavlink.MAVLink(None, srcSystem=1, srcComponent=comp))
    out = [fe.on_message(m) for m in PARSER.parse_buffer(msg.pack(mav)) or []]
    return [f for f in out if f is not None]


def test_messages_are_routed_by_type_and_sender():
    fe = VisionFrontEnd(VisionConfig(intrinsics=K))
    wire(fe, mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0, 0, 0), comp=2)  # not the autopilot
    wire(fe, mavlink.MAVLink_sys_status_message(*([0] * 13)))  # not the front end's
    assert fe._attitude.t_s == []
    wire(fe, mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0, 0, 0))
    wire(fe, mavlink.MAVLink_distance_sensor_message(1000, 10, 4000, 400, 0, 0, 25, 0))
    wire(fe, mavlink.MAVLink_local_position_ned_message(1000, 0, 0, -4, 0, 0, 0.5))
    assert fe._attitude.t_s == [1.0] and fe._range.values == [4.0] and fe._vz.values == [0.5]
    assert fe.mount is Mount.FIXED
    info = mavlink.MAVLink_camera_information_message(
        0, b"v" * 32, b"m" * 32, 0, 4.0, 6.4, 4.8, 640, 480, 0, 0, 0, b"", 154
    )
    wire(fe, info, comp=100)
    assert fe.gimbal_compid == 154 and fe.mount is Mount.FIXED  # named, not yet heard
    wire(fe, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GIMBAL, 8, 0, 0, 0, 3), comp=154)
    assert fe.mount is Mount.GIMBAL


# ---------------------------------------------------------------------------- pinned to the code before
CORNERS_PX = np.array([[260.0, 190.0], [371.0, 196.0], [365.0, 301.0], [255.0, 296.0]])
#: sha256 of every report's and fix's numbers in :func:`scripted_run` over the six cases, as the
#: code before the split into stages (issue 13) gave them: the split changed no bit
PINNED_SHA256 = "c6894f132e5e2345ca8d05a7c62b0e6f564201b91c4d5ba1bb4420ac037d8b20"


def detect(fe: VisionFrontEnd, seq: int, t_s: float, shift_px) -> None:
    """A detection of the outer marker (synthetic corners) exposed at t_s, waiting for its attitude."""
    corners = CORNERS_PX + np.array(shift_px)
    side = float(np.min(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
    det = Detection(0, 1.4, corners, side)
    xy = normalised(corners, K)
    pnp = pnp_pose(det, K)
    assert pnp is not None
    fe._f_px = 320.0
    fe._pending.append(_Pending(seq, t_s, det, diagonal_centre(xy), xy, pnp))


def scripted_run(cfg: VisionConfig, gimbal_flags: int | None = None):
    """0.6 s of ATTITUDE (100 Hz), DISTANCE_SENSOR (10 Hz, one to the ground, one out of range),
    LOCAL_POSITION_NED (50 Hz) and, on a gimbal, its statuses (50 Hz); six detections, the
    last still waiting at the end. Its reports, fixes and counters."""
    reports: list[VisionReport] = []
    fe = VisionFrontEnd(cfg, on_report=reports.append)
    fixes: list[VisionFix] = []
    if gimbal_flags is not None:
        info = mavlink.MAVLink_camera_information_message(
            0, b"v" * 32, b"m" * 32, 0, 4.0, 6.4, 4.8, 640, 480, 0, 0, 0, b"", 154
        )
        wire(fe, info, 100)
        wire(fe, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GIMBAL, 8, 0, 0, 0, 3), 154)
    ranges_cm = {0: 412, 10: 405, 20: 548, 30: 390, 40: 0, 50: 372}
    for step in range(61):
        ms = 1000 + 10 * step
        if gimbal_flags is not None and step % 2 == 0:
            a = 0.02 * step
            q = (math.cos(a), 0.1 * math.sin(a), -0.6, 0.05)
            n = math.sqrt(sum(c * c for c in q))
            status = mavlink.MAVLink_gimbal_device_attitude_status_message(
                1, 1, ms, gimbal_flags, [c / n for c in q], 0.0, 0.0, 0.0, 0, 0.4 - 0.01 * step, 0.0, 0
            )
            fixes += wire(fe, status, 154)
        if step % 10 == 0:
            cm = ranges_cm.get(step, 400)
            wire(fe, mavlink.MAVLink_distance_sensor_message(ms, 10, 4000, cm, 0, 0, 25, 0))
        if step % 2 == 1:
            wire(fe, mavlink.MAVLink_local_position_ned_message(ms, 0, 0, -4, 0, 0, 0.25 + 0.01 * step))
        if step in (5, 12, 23, 34, 41, 52):
            detect(fe, step, (ms - 3) / 1000.0 if step != 52 else 1.6195, (step, -step / 2))
        t_s = ms / 1000.0
        yaw = math.atan2(math.sin(3.12 + 0.3 * t_s), math.cos(3.12 + 0.3 * t_s))
        roll, pitch = 0.08 * math.sin(7 * t_s), -0.05 + 0.04 * math.cos(5 * t_s)
        fixes += wire(fe, mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, 0, 0, 0))
    return reports, fixes, fe.stats()


def numbers(x) -> list[float]:
    """Every number in a report, fix or tuple, in order (None as NaN, enums as their index)."""
    if x is None:
        return [math.nan]
    if isinstance(x, HeightSource):
        return [float(list(HeightSource).index(x))]
    if isinstance(x, (VisionReport, VisionFix)):
        return [v for name in x.__slots__ for v in numbers(getattr(x, name))]
    if isinstance(x, (tuple, list)):
        return [v for item in x for v in numbers(item)]
    return [float(x)]


def scripted_digest() -> str:
    base = dict(intrinsics=K, offset_frd_m=(0.05, -0.02, 0.1), mounting_rpy_deg=(2.0, -3.0, 1.0))
    runs = [scripted_run(VisionConfig(fix_source=src, **base)) for src in FixSource]
    for flags in (
        mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
        mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME,
        0,
    ):
        runs.append(scripted_run(VisionConfig(**base), flags))
    h = hashlib.sha256()
    for reports, fixes, stats in runs:
        values = numbers(reports) + numbers(fixes) + [float(v) for v in stats.values()]
        h.update(struct.pack(f"<{len(values)}d", *values))
    return h.hexdigest()


def test_the_scripted_stream_gives_bit_for_bit_what_the_code_before_the_split_gave():
    reports, fixes, stats = scripted_run(VisionConfig(intrinsics=K))
    assert len(reports) == 5 and len(fixes) == 5 and stats["fixes"] == 5  # the sixth still waits
    assert scripted_digest() == PINNED_SHA256


def test_exposure_attitude_is_a_value():
    att = level_fixed()
    with pytest.raises(AttributeError):
        att.euler_rad = (1.0, 0.0, 0.0)  # type: ignore[misc]
    assert isinstance(att, ExposureAttitude)
