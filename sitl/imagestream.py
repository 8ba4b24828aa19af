"""The SITL camera participant (1/100): renders frames and streams them over MAVLink.

Protocol (MAVLink image transmission, common dialect):

- The companion asks for the stream with a DATA_TRANSMISSION_HANDSHAKE (any type; ours is
  JPEG). From then on, every ``1/rate_hz`` the camera exposes a frame (rendered from the true
  pose at that tick, :mod:`sitl.camera`), JPEG-encodes it and, ``latency_s`` later, sends
  ``CAMERA_TRIGGER`` (``time_usec`` = exposure time on the autopilot clock, ``seq`` = frame
  number), then a DATA_TRANSMISSION_HANDSHAKE describing the frame (type JPEG, size, width,
  height, packets, payload 253, quality), then its ENCAPSULATED_DATA chunks ``seqnr`` 0..n-1,
  back to back (so their link sequence numbers are consecutive). A dropped frame
  (``drop_probability``) is not sent at all: its trigger number is skipped.
- Each JPEG carries a COM segment ``DLK1`` right after SOI with the frame number, the exposure
  time and the CRC-32 of the rest of the file, so a receiver can prove a reassembled frame
  intact. It is plain JPEG: any decoder ignores COM segments.
- REQUEST_MESSAGE (512) for CAMERA_INFORMATION (259), or the legacy
  REQUEST_CAMERA_INFORMATION (521), gets a COMMAND_ACK and CAMERA_INFORMATION (focal length
  and sensor size in mm, resolution, and ``gimbal_device_id``: 154 when the camera rides the
  gimbal of sitl/gimbal_device.py, whose attitude at the exposure it then renders from, else 0); any other command addressed to 1/100 is acknowledged
  UNSUPPORTED (an unknown broadcast one is left to the components that know it). A HEARTBEAT
  (MAV_TYPE_CAMERA) goes out at 1 Hz.

The participant is a tick participant of the SITL main loop: ``on_tick(t_s, world)`` returns
the messages to send now, ``handle(msg)`` the replies to a message addressed to it (the SITL
routes the stream request, which has no target fields, to its components). Rendering,
encoding and framing (the messages, their payloads laid out: :class:`EncapsulatedChunk`) run on
one worker thread between exposure and send time, which in lockstep overlaps the companion's
turn; the frame is collected at its send time, so the stream is the same whatever the thread's
timing. :func:`camera_participant`
builds one from a mission.
"""

from __future__ import annotations

import math
import struct
import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from missionfile import Mission
from sitl.camera import Scene, SceneGeometry, deck_texture, make_scene, render
from sitl.camera_config import CameraConfig, load_camera_config
from sitl.gimbal_config import Mount
from sitl.gimbal_device import GimbalDevice, GimbalManager
from sitl.mav import mavlink, pack_laid_out

PAYLOAD_BYTES = 253
COM_TAG = b"DLK1"
_COM_BODY = struct.Struct("<4sIQI")  # tag, frame seq, exposure time_usec, crc32 of the rest
HEARTBEAT_PERIOD_S = 1.0
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED


def encode_jpeg(img: np.ndarray, quality: int, seq: int, exposure_usec: int) -> bytes:
    """JPEG bytes of ``img`` with the ``DLK1`` COM segment (frame seq, exposure, CRC-32) after SOI.

    A grey image gives a one-component (luma only) JPEG. Its Huffman tables are optimised for the
    frame (libjpeg's ``optimize_coding``): lossless, the same decoded pixels, 10-15 % fewer bytes and
    so fewer ENCAPSULATED_DATA chunks to pack, send, parse and reassemble.
    """
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality), cv2.IMWRITE_JPEG_OPTIMIZE, 1]
    ok, buf = cv2.imencode(".jpg", img, params)
    if not ok:
        raise RuntimeError("OpenCV could not encode the camera frame as JPEG")
    body = buf.tobytes()[2:]
    com = _COM_BODY.pack(COM_TAG, seq & 0xFFFFFFFF, exposure_usec, zlib.crc32(body))
    return b"\xff\xd8\xff\xfe" + struct.pack(">H", len(com) + 2) + com + body


def frame_messages(
    jpeg: bytes, width_px: int, height_px: int, quality: int, exposure_usec: int, seq: int
) -> list[mavlink.MAVLink_message]:
    """CAMERA_TRIGGER, the frame's handshake and its ENCAPSULATED_DATA chunks, in send order."""
    packets = max(1, math.ceil(len(jpeg) / PAYLOAD_BYTES))
    out: list[mavlink.MAVLink_message] = [
        mavlink.MAVLink_camera_trigger_message(exposure_usec, seq & 0xFFFFFFFF),
        mavlink.MAVLink_data_transmission_handshake_message(
            mavlink.MAVLINK_DATA_STREAM_IMG_JPEG,
            len(jpeg),
            width_px,
            height_px,
            packets,
            PAYLOAD_BYTES,
            quality,
        ),
    ]
    padded = jpeg + bytes(packets * PAYLOAD_BYTES - len(jpeg))
    for i in range(packets):
        out.append(EncapsulatedChunk(i, padded[i * PAYLOAD_BYTES : (i + 1) * PAYLOAD_BYTES]))
    return out


_SEQNR = struct.Struct("<H")


class EncapsulatedChunk(mavlink.MAVLink_encapsulated_data_message):
    """ENCAPSULATED_DATA whose payload bytes are laid out once, when the chunk is built.

        pymavlink's own ``pack`` re-lays the payload on every call from 253 separate list items
        (struct.pack with 254 arguments, ~10 us) and strips the zero padding byte by byte; this one
        hands the same payload, already laid out and stripped, to pymavlink's ``_pack`` (sitl/mav.py
    :func:`~sitl.mav.pack_laid_out`), which does
        the rest as always (header with the link's sequence number and ids, CRC, signing). The bytes
        on the wire are exactly pymavlink's (tests). The camera builds its chunks on the render
        worker thread, so what remains on the SITL's send path is the header and the CRC.
    """

    def __init__(self, seqnr: int, data: bytes) -> None:
        super().__init__(seqnr, data)
        payload = _SEQNR.pack(seqnr) + bytes(data)
        # MAVLink 2 truncates trailing zero bytes (keeping at least one): done here, once
        self._laid_out = payload.rstrip(b"\0") or payload[:1]

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1:  # MAVLink 1 sends the full payload: pymavlink's own path
            return super().pack(mav, force_mavlink1=True)
        return pack_laid_out(self, mav, self._laid_out)


def camera_information(
    cfg: CameraConfig, t_s: float, gimbal_device_id: int = 0
) -> mavlink.MAVLink_camera_information_message:
    """CAMERA_INFORMATION: intrinsics as focal length and sensor size (mm) plus resolution, and the
    component id of the gimbal device carrying the camera (0: none, the camera is fixed)."""
    pitch = cfg.pixel_pitch_mm
    return mavlink.MAVLink_camera_information_message(
        time_boot_ms=_ms(t_s),
        vendor_name=list(b"deckland".ljust(32, b"\0")),
        model_name=list(b"sitl-downward".ljust(32, b"\0")),
        firmware_version=1,
        focal_length=cfg.fx_px * pitch,
        sensor_size_h=cfg.width_px * pitch,
        sensor_size_v=cfg.height_px * pitch,
        resolution_h=cfg.width_px,
        resolution_v=cfg.height_px,
        lens_id=0,
        flags=0,
        cam_definition_version=0,
        cam_definition_uri=b"",
        gimbal_device_id=gimbal_device_id,
        camera_device_id=0,
    )


def _ms(t_s: float) -> int:
    return max(0, round(t_s * 1000.0)) & 0xFFFFFFFF


@dataclass(frozen=True, slots=True)
class Truth:
    """The pose the camera renders from: vehicle (body origin, FRD->NED quaternion) and platform."""

    p_body_ned_m: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    platform_p_ned_m: tuple[float, float, float]
    platform_yaw_rad: float
    r_ned_cam: np.ndarray | None = None  # the camera's R_C^I on a gimbal (None: the body mounting)


def truth_of(world: Any) -> Truth:
    """Read the vehicle and platform truth from a SITL world snapshot.

    Accepts ``world.vehicle`` (with ``p_ned_m`` and ``q_wxyz`` or ``q``) and ``world.platform``
    (``p_ned_m``, ``yaw_rad``), or the same names flat on ``world`` (``p_ned_m``, ``q_wxyz``,
    ``platform``).
    """
    veh = getattr(world, "vehicle", world)
    q = getattr(veh, "q_wxyz", None)
    if q is None:
        q = veh.q
    plat = world.platform
    return Truth(tuple(veh.p_ned_m), tuple(q), tuple(plat.p_ned_m), float(plat.yaw_rad))


@dataclass(slots=True)
class CameraCounters:
    requests: int = 0
    exposed: int = 0
    dropped: int = 0
    bad_pose: int = 0
    sent: int = 0
    bytes_sent: int = 0


class CameraParticipant:
    """Component 1/100 of the SITL: see the module docstring."""

    sysid = 1
    compid = mavlink.MAV_COMP_ID_CAMERA

    def __init__(
        self,
        cfg: CameraConfig,
        geometry: SceneGeometry | None = None,
        seed: int = 0,
        scene: Scene | None = None,
        gimbal: GimbalDevice | None = None,
    ) -> None:
        self.cfg = cfg
        self.gimbal = gimbal
        self.geometry = geometry or SceneGeometry()
        self._rng = np.random.default_rng([seed, 100])
        self.streaming = False
        self.counters = CameraCounters()
        self._seq = 0
        self._next_exposure_t_s: float | None = None
        # frames exposed, rendered, JPEG-encoded and framed on a worker thread (OpenCV releases
        # the GIL), so that in lockstep the work overlaps the companion's turn; each is collected
        # at its send time, so the output does not depend on the thread's timing
        self._pending: list[tuple[float, Future]] = []
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="camera-render")
        # the scene (textures, noise bank: ~0.2 s of CPU) is built on the worker too, while the
        # SITL finishes starting and waits for its client; the first frame's job queues behind
        # it. What can be wrong in the configuration is found now: the pad must fit on the deck.
        self._scene = scene
        self._scene_job: Future | None = None
        if scene is None:
            deck_texture(cfg.pad, self.geometry)
            self._scene_job = self._worker.submit(make_scene, cfg, self.geometry, seed)
        self._last_heartbeat_t_s: float | None = None
        self._t_s = 0.0

    @property
    def scene(self) -> Scene:
        """The rendering scene (waits for it if it is still being built)."""
        if self._scene is None:
            assert self._scene_job is not None  # built at construction when no scene was given
            self._scene = self._scene_job.result()
        return self._scene

    # ------------------------------------------------------------------ requests
    def handle(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message] | None:
        """Replies to a message addressed to this component (or broadcast)."""
        kind = msg.get_type()
        if kind == "DATA_TRANSMISSION_HANDSHAKE":
            self.counters.requests += 1
            if not self.streaming:
                self.streaming = True
                self._next_exposure_t_s = None
            return None
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if getattr(msg, "target_component", 0) not in (0, self.compid):
                return None
            return self._command(msg)
        return None

    def _command(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        cmd = int(msg.command)
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        wants_info = cmd == mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION or (
            cmd == mavlink.MAV_CMD_REQUEST_MESSAGE
            and _finite(msg.param1)
            and int(msg.param1) == mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION
        )
        if not wants_info and getattr(msg, "target_component", 0) == 0:
            return []  # a broadcast command we do not know: the components that do will answer
        result = MAV_RESULT_ACCEPTED if wants_info else MAV_RESULT_UNSUPPORTED
        ack = mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, src_sys, src_comp)
        gimbal_id = self.gimbal.compid if self.gimbal is not None else 0
        return [ack, camera_information(self.cfg, self._t_s, gimbal_id)] if wants_info else [ack]

    # ------------------------------------------------------------------ ticks
    def on_tick(self, t_s: float, world: Any) -> list[mavlink.MAVLink_message]:
        """Expose a frame when one is due, and send those whose latency has elapsed."""
        self._t_s = t_s
        out: list[mavlink.MAVLink_message] = []
        if self._last_heartbeat_t_s is None or t_s - self._last_heartbeat_t_s >= HEARTBEAT_PERIOD_S - 1e-9:
            self._last_heartbeat_t_s = t_s
            out.append(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
                )
            )
        if self.streaming:
            if self._next_exposure_t_s is None:
                self._next_exposure_t_s = t_s
            if t_s >= self._next_exposure_t_s - 1e-9:
                self._expose(t_s, world)
                period = self.cfg.period_s
                while self._next_exposure_t_s <= t_s + 1e-9:
                    self._next_exposure_t_s += period
        while self._pending and self._pending[0][0] <= t_s + 1e-9:
            _, pending = self._pending.pop(0)
            out.extend(self._frame(pending))
            self.counters.sent += 1
        return out

    def _expose(self, t_s: float, world: Any) -> None:
        seq = self._seq
        self._seq += 1
        self.counters.exposed += 1
        if self.cfg.drop_probability > 0 and self._rng.random() < self.cfg.drop_probability:
            self.counters.dropped += 1
            return
        truth = truth_of(world)
        if self.gimbal is not None:
            truth = replace(truth, r_ned_cam=self.gimbal.r_ned_cam_at(t_s, world))
        exposure_usec = max(0, round(t_s * 1e6))
        job = self._worker.submit(self._render_frame, truth, seq, exposure_usec)
        self._pending.append((t_s + self.cfg.latency_s, job))

    def _render_frame(
        self, truth: Truth, seq: int, exposure_usec: int
    ) -> tuple[int, list[mavlink.MAVLink_message]]:
        """Render, encode and frame one exposure (on the worker thread): JPEG size, messages."""
        img = render(
            self.scene,
            truth.p_body_ned_m,
            truth.q_wxyz,
            self.geometry.deck_top_ned_m(truth.platform_p_ned_m),
            truth.platform_yaw_rad,
            seq,
            truth.r_ned_cam,
        )
        cfg = self.cfg
        jpeg = encode_jpeg(img, cfg.jpeg_quality, seq, exposure_usec)
        return len(jpeg), frame_messages(
            jpeg, cfg.width_px, cfg.height_px, cfg.jpeg_quality, exposure_usec, seq
        )

    def _frame(self, job: Future) -> list[mavlink.MAVLink_message]:
        try:
            size, msgs = job.result()
        except ValueError:  # an unusable pose (e.g. a NaN quaternion): no frame, counted
            self.counters.dropped += 1
            self.counters.bad_pose += 1
            return []
        self.counters.bytes_sent += size
        return msgs

    def close(self) -> None:
        """Stop the render thread (pending frames are finished first)."""
        self._worker.shutdown(wait=True)


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def camera_participant(mission: Mission | None, physics: Any = None, seed: int = 1) -> CameraParticipant:
    """The camera of a mission: ``[camera]`` plus the deck and ground geometry of the world.

    ``physics`` is the SITL's PhysicsConfig (``.platform.deck_length_m``, ``deck_width_m``,
    ``deck_height_m``, ``.world.ground_z_m``); without it the paper's geometry is used.
    Register the result with ``SitlApp.add_participant``.
    """
    geometry = SceneGeometry()
    if physics is not None:
        geometry = SceneGeometry(
            deck_length_m=physics.platform.deck_length_m,
            deck_width_m=physics.platform.deck_width_m,
            ground_z_m=physics.world.ground_z_m,
            deck_height_m=physics.platform.deck_height_m,
        )
    return CameraParticipant(load_camera_config(mission), geometry, seed=seed)


def camera_participants(mission: Mission | None, physics: Any = None, seed: int = 1) -> list[Any]:
    """The tick participants of a mission's camera: the camera alone (``[camera] mount = "fixed"``),
    or the gimbal device (1/154), its manager (1/1) and the camera it carries (``"gimbal"``).
    Register each with ``SitlApp.add_participant``."""
    cam = camera_participant(mission, physics, seed)
    if cam.cfg.mount is not Mount.GIMBAL:
        return [cam]
    device = GimbalDevice(cam.cfg.gimbal)
    cam.gimbal = device
    return [device, GimbalManager(device), cam]
