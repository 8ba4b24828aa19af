"""Per-frame cost of the vision path at 640x480, on one core (OpenCV limited to one thread).

Companion: reassemble (parsed ENCAPSULATED_DATA etc. into VisionFrontEnd.on_message) +
JPEG decode + ArUco detection + eq. (6) and PnP. Baseline in the same run: cv2.imdecode +
detectMarkers with OpenCV's default detector parameters on the same JPEG files.

SITL: render + JPEG encode + framing into messages + pymavlink packing (what the SITL link
does with the participant's messages). Baseline in the same run: the obvious renderer (both
planes warped over the whole frame from their finest texture, the ground tiled with
BORDER_WRAP) with the same encode, framing and packing. The packing alone (the SITL main
thread's share: everything else runs on the camera's render thread) is compared with
pymavlink's stock ENCAPSULATED_DATA packing of the same chunks.

Times are this thread's CPU time (``time.thread_time``), so other processes on a shared
machine do not inflate them. Also shown: pymavlink parsing of a frame's datagrams (the companion link's cost, outside the
vision budget). Frames follow a descent from 10 m to 0.3 m over the pad with a slow orbit and
tilts up to 0.3 rad.

    python benchmarks/bench_vision.py [--frames N] [--truth RUN_DIR/truth.csv]

``--truth``: the frames a flown mission's camera saw (its truth.csv at the camera rate: the
paper mission's are smaller JPEGs than the descent's, and a third show no pad), so that the
per-frame figures are the mission's. The issue's aims (SITL <= 1.5 ms, companion <= 1.0 ms,
median) are printed beside the figures.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from benchstats import p99
from pymavlink.dialects.v20 import common as mavlink
from scipy.spatial.transform import Rotation

from companion.vision import VisionFrontEnd
from companion.vision_config import VisionConfig
from sitl import camera as sitl_camera
from sitl.camera import SceneGeometry, render
from sitl.camera_config import CameraConfig
from sitl.imagestream import CameraParticipant, encode_jpeg, frame_messages

#: CPU time of this thread: OpenCV runs on this one thread (setNumThreads(1)), and time while
#: the scheduler runs other processes (the machine is shared) is not counted.
clock = time.thread_time


def stats(name: str, samples_s: list[float], baseline_s: list[float] | None = None) -> None:
    a = np.asarray(samples_s) * 1e3
    line = f"{name:48s} median {np.median(a):6.3f} ms   p99 {p99(a):6.3f} ms"
    if baseline_s is not None:
        line += f"   ratio to baseline {np.median(a) / (np.median(baseline_s) * 1e3):5.2f}"
    print(line)


#: issue 12's aims per camera frame (median, one core)
SITL_AIM_MS = 1.5
COMPANION_AIM_MS = 1.0


def aim(name: str, samples_s: list[float], aim_ms: float) -> None:
    med = float(np.median(samples_s)) * 1e3
    verdict = "met" if med <= aim_ms else f"missed by {med - aim_ms:.3f} ms"
    print(f"  aim (issue 12): {name} median <= {aim_ms} ms: {verdict}")


def naive_render(scene, p_body, q, plat, yaw, index):
    """The obvious renderer, for the baseline: both planes warped over the whole frame from
    their finest texture (ground tiled by BORDER_WRAP), then noise."""
    k = scene.intrinsics
    pose = sitl_camera.camera_pose(scene, p_body, q)
    img = np.zeros((k.height_px, k.width_px), np.uint8)
    hg = sitl_camera.plane_homography(
        k, pose, (0.0, 0.0, scene.geometry.ground_z_m), np.eye(3)[0], np.eye(3)[1]
    )
    ground = scene.ground_levels[0][: sitl_camera.GROUND_TILE_PX, : sitl_camera.GROUND_TILE_PX]
    m = sitl_camera._texture_map(sitl_camera.GROUND_TEXEL_M, 0, 0.0, 0.0, -1.0)
    cv2.warpPerspective(ground, hg @ m, (k.width_px, k.height_px), dst=img, borderMode=cv2.BORDER_WRAP)
    hd = sitl_camera.deck_homography(scene, pose, plat, yaw)
    md = sitl_camera._texture_map(
        sitl_camera.DECK_TEXEL_M, 0, scene.geometry.deck_length_m / 2, -scene.geometry.deck_width_m / 2, -1.0
    )
    cv2.warpPerspective(
        scene.deck_levels[0], hd @ md, (k.width_px, k.height_px), dst=img, borderMode=cv2.BORDER_TRANSPARENT
    )
    cv2.add(img, scene.noise_pos[0][: k.height_px, : k.width_px], dst=img)
    cv2.subtract(img, scene.noise_neg[0][: k.height_px, : k.width_px], dst=img)
    return img


@dataclass(frozen=True, slots=True)
class View:
    """One exposure: the vehicle's body origin (NED), attitude, and the deck top's pose."""

    p_body_ned_m: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    euler_rad: tuple[float, float, float]
    deck_top_ned_m: tuple[float, float, float]
    deck_yaw_rad: float


def poses(n: int):
    """The synthetic descent: 10 m -> 0.3 m over the pad, a slow orbit, tilts up to 0.3 rad."""
    for i in range(n):
        s = i / max(1, n - 1)
        h = 10.0 * (0.03**s)  # 10 m -> 0.3 m, geometric
        ang = 2 * math.pi * 2 * s
        r = 0.25 * h
        euler = (0.3 * math.sin(5 * ang), 0.3 * math.cos(3 * ang), ang)
        q = tuple(Rotation.from_euler("ZYX", euler[::-1]).as_quat(scalar_first=True))
        yield View((r * math.cos(ang), r * math.sin(ang), -h), q, euler, (0.0, 0.0, 0.0), 0.3)


def flown_views(truth_csv: Path, rate_hz: float, geometry: SceneGeometry):
    """The exposures of a flown mission: its truth.csv rows at the camera rate (the true vehicle
    and platform poses the SITL's camera rendered from)."""
    with truth_csv.open(newline="") as f:
        rows = list(csv.DictReader(f))
    next_t = 0.0
    for r in rows:
        if float(r["t_s"]) + 1e-9 < next_t:
            continue
        next_t += 1.0 / rate_hz
        v = [float(r[k]) for k in ("p_n_m", "p_e_m", "p_d_m", "qw", "qx", "qy", "qz")]
        euler = (float(r["roll_rad"]), float(r["pitch_rad"]), float(r["yaw_rad"]))
        plat = (float(r["plat_p_n_m"]), float(r["plat_p_e_m"]), float(r["plat_p_d_m"]))
        yield View(
            (v[0], v[1], v[2]),
            (v[3], v[4], v[5], v[6]),
            euler,
            geometry.deck_top_ned_m(plat),
            float(r["plat_yaw_rad"]),
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument(
        "--truth",
        type=Path,
        default=None,
        help="a flown mission's truth.csv: its exposures at the camera rate instead of the descent",
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)

    cam_cfg = CameraConfig()
    cam = CameraParticipant(cam_cfg, seed=1)
    fe = VisionFrontEnd(VisionConfig())
    cam_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    ap_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    for m in fe.start_messages():
        for r in cam.handle(m) or []:
            for p in parser.parse_buffer(r.pack(cam_mav)):
                fe.on_message(p)
            cam_mav.seq = (cam_mav.seq + 1) % 256

    sitl_t, enc_t, naive_t, comp_t, base_t, parse_t, sizes = [], [], [], [], [], [], []
    pack_t, stock_pack_t = [], []
    stock_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    jpegs = []
    fixes = 0
    default_det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_50), cv2.aruco.DetectorParameters()
    )
    if args.truth is not None:
        views = list(flown_views(args.truth, cam_cfg.rate_hz, cam.geometry))
        where = f"the exposures of {args.truth}"
    else:
        views = list(poses(args.frames))
        where = "10 m -> 0.3 m"
    for i, view in enumerate(views):
        t_s = (1000 + round(i * 1000 / 30)) / 1000.0  # exposures on the 1 ms autopilot clock
        p_body, q, euler = view.p_body_ned_m, view.q_wxyz, view.euler_rad
        plat, yaw = view.deck_top_ned_m, view.deck_yaw_rad
        # --- SITL: render + encode + frame + pack
        t0 = clock()
        img = render(cam.scene, p_body, q, plat, yaw, i)
        usec = round(t_s * 1e6)
        jpeg = encode_jpeg(img, cam_cfg.jpeg_quality, i, usec)
        msgs = frame_messages(jpeg, 640, 480, cam_cfg.jpeg_quality, usec, i)
        t1 = clock()
        datagrams = []
        for m in msgs:
            datagrams.append(m.pack(cam_mav))
            cam_mav.seq = (cam_mav.seq + 1) % 256
        t2 = clock()
        sitl_t.append(t2 - t0)
        pack_t.append(t2 - t1)
        stock = [
            mavlink.MAVLink_encapsulated_data_message(m.seqnr, list(m.data))
            if m.get_type() == "ENCAPSULATED_DATA"
            else m
            for m in msgs
        ]
        t0 = clock()
        for m in stock:
            m.pack(stock_mav)
            stock_mav.seq = (stock_mav.seq + 1) % 256
        stock_pack_t.append(clock() - t0)
        t0 = clock()
        cv2.imencode(
            ".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, cam_cfg.jpeg_quality, cv2.IMWRITE_JPEG_OPTIMIZE, 1]
        )
        enc_t.append(clock() - t0)
        t0 = clock()
        naive = naive_render(cam.scene, p_body, q, plat, yaw, i)
        njpeg = encode_jpeg(naive, cam_cfg.jpeg_quality, i, usec)
        for m in frame_messages(njpeg, 640, 480, cam_cfg.jpeg_quality, usec, i):
            m.pack(cam_mav)
        naive_t.append(clock() - t0)
        sizes.append(len(jpeg))
        jpegs.append(jpeg)
        # --- link: parse (not part of the vision budget)
        t0 = clock()
        parsed = []
        for d in datagrams:
            parsed.extend(parser.parse_buffer(d))
        parse_t.append(clock() - t0)
        # rangefinder + the attitude at exposure (the companion has them before the frame)
        rot = Rotation.from_euler("ZYX", euler[::-1]).as_matrix()
        rng_m = max(0.1, (plat[2] - p_body[2]) / rot[2, 2])  # to the deck top's plane
        ms = round(t_s * 1000)
        for m in (
            mavlink.MAVLink_distance_sensor_message(ms, 10, 4000, round(rng_m * 100), 0, 0, 25, 0),
            mavlink.MAVLink_attitude_message(ms, *euler, 0, 0, 0),
        ):
            for pm in parser.parse_buffer(m.pack(ap_mav)):
                fe.on_message(pm)
            ap_mav.seq = (ap_mav.seq + 1) % 256
        # --- companion: reassemble + decode + detect + (6)
        t0 = clock()
        for pm in parsed:
            if fe.on_message(pm) is not None:
                fixes += 1
        comp_t.append(clock() - t0)
        # --- baseline: decode + default detection
        t0 = clock()
        g = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
        default_det.detectMarkers(g)
        base_t.append(clock() - t0)

    n = len(views)
    print(f"vision path, {n} frames 640x480 ({where}), one OpenCV thread; fixes {fixes}/{n}")
    print(
        f"JPEG q{cam_cfg.jpeg_quality}: median {np.median(sizes) / 1000:.1f} kB, "
        f"max {max(sizes) / 1000:.1f} kB, median {np.median([math.ceil(s / 253) for s in sizes]):.0f} chunks"
    )
    stats("SITL render + encode + frame + pack", sitl_t, naive_t)
    aim("SITL render + encode + frame + pack", sitl_t, SITL_AIM_MS)
    stats("  baseline: naive full-frame render, same rest", naive_t)
    stats("  of which cv2.imencode alone", enc_t)
    stats("  of which packing (the SITL main thread's share)", pack_t, stock_pack_t)
    stats("    reference: pymavlink's stock chunk packing", stock_pack_t)
    stats("companion reassemble + decode + detect + (6)", comp_t, base_t)
    aim("companion reassemble + decode + detect + (6)", comp_t, COMPANION_AIM_MS)
    stats("  baseline: imdecode + default detectMarkers", base_t)
    stats("link: pymavlink parse of a frame (not vision)", parse_t)
    print(
        f"counters: {fe.counters.as_dict()}  link: frames_ok={fe.link.frames_ok} dropped={fe.link.frames_dropped}"
    )


if __name__ == "__main__":
    main()
