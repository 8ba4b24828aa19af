"""The SITL camera participant (1/100) on the wire: real UDP sockets, real pymavlink framing.

The companion side here is a bare pymavlink endpoint, so what is asserted is the protocol
itself: stream request -> per frame CAMERA_TRIGGER, DATA_TRANSMISSION_HANDSHAKE, chunks;
CAMERA_INFORMATION on request; COMMAND_ACK for every command to 1/100; latency and drops.
"""

import math
import socket
import struct
import zlib
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.camera_config import CameraConfig
from sitl.imagestream import CameraParticipant, EncapsulatedChunk, encode_jpeg

pytestmark = pytest.mark.timeout(60)


def world(h=2.0):
    return SimpleNamespace(
        vehicle=SimpleNamespace(p_ned_m=(0.0, 0.0, -h), q_wxyz=(1.0, 0.0, 0.0, 0.0)),
        platform=SimpleNamespace(p_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.0),
    )


class Wire:
    """Two UDP sockets on 127.0.0.1: the SITL camera's and the companion's."""

    def __init__(self):
        self.sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.comp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for s in (self.sitl, self.comp):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.5)
        self.cam_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
        self.comp_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self.rx_sitl = mavlink.MAVLink(None)
        self.rx_comp = mavlink.MAVLink(None)

    def close(self):
        self.sitl.close()
        self.comp.close()

    @staticmethod
    def _send(sock, mav, msgs, addr):
        for m in msgs:
            sock.sendto(m.pack(mav), addr)
            mav.seq = (mav.seq + 1) % 256

    def to_camera(self, cam, msgs):
        """Companion -> SITL over UDP; the SITL feeds what it parses to the participant."""
        self._send(self.comp, self.comp_mav, msgs, self.sitl.getsockname())
        replies = []
        for _ in msgs:
            data = self.sitl.recv(65535)
            for m in self.rx_sitl.parse_buffer(data) or []:
                replies.extend(cam.handle(m) or [])
        self.from_camera(replies)

    def from_camera(self, msgs):
        self._send(self.sitl, self.cam_mav, msgs, self.comp.getsockname())

    def received(self, n):
        out = []
        for _ in range(n):
            out.extend(self.rx_comp.parse_buffer(self.comp.recv(65535)) or [])
        return out


@pytest.fixture
def wire():
    w = Wire()
    try:
        yield w
    finally:
        w.close()


def request_stream():
    return mavlink.MAVLink_data_transmission_handshake_message(0, 0, 0, 0, 0, 253, 0)


def run_ticks(cam, wire, t0, t1, dt=0.01, h=2.0):
    """Tick the participant from t0 to t1, send everything, return what the companion parsed."""
    n = 0
    for k in range(round((t1 - t0) / dt) + 1):
        msgs = cam.on_tick(t0 + k * dt, world(h))
        wire.from_camera(msgs)
        n += len(msgs)
    return wire.received(n)


def test_stream_frames_are_trigger_handshake_chunks(wire):
    cfg = CameraConfig(latency_s=0.03)
    cam = CameraParticipant(cfg, seed=1)
    wire.to_camera(cam, [request_stream()])
    got = [m for m in run_ticks(cam, wire, 0.0, 0.2) if m.get_type() != "HEARTBEAT"]
    kinds = [m.get_type() for m in got]
    assert kinds[0] == "CAMERA_TRIGGER" and kinds[1] == "DATA_TRANSMISSION_HANDSHAKE"
    triggers = [m for m in got if m.get_type() == "CAMERA_TRIGGER"]
    # exposures every 1/30 s on the 100 Hz tick grid: 0.00, 0.04, 0.07, 0.10, ...
    assert [t.seq for t in triggers] == list(range(len(triggers)))
    assert len(triggers) == 6  # exposed by 0.17 s, sent 30 ms later within 0.2 s
    assert triggers[0].time_usec == 0 and triggers[1].time_usec == 40_000
    i = 0
    while i < len(got):
        trig, hs = got[i], got[i + 1]
        assert trig.get_type() == "CAMERA_TRIGGER" and hs.get_type() == "DATA_TRANSMISSION_HANDSHAKE"
        assert (hs.type, hs.width, hs.height, hs.payload, hs.jpg_quality) == (
            0,
            640,
            480,
            253,
            cfg.jpeg_quality,
        )
        assert hs.packets == math.ceil(hs.size / 253)
        chunks = got[i + 2 : i + 2 + hs.packets]
        assert [c.seqnr for c in chunks] == list(range(hs.packets))
        data = b"".join(bytes(c.data) for c in chunks)[: hs.size]
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
        assert img.shape == (480, 640)
        i += 2 + hs.packets


def test_frames_arrive_latency_after_exposure(wire):
    cam = CameraParticipant(CameraConfig(latency_s=0.05), seed=1)
    wire.to_camera(cam, [request_stream()])
    assert all(m.get_type() == "HEARTBEAT" for m in cam.on_tick(0.0, world()))  # exposes, sends nothing yet
    assert cam.on_tick(0.04, world()) == []
    sent = cam.on_tick(0.05, world())
    assert sent[0].get_type() == "CAMERA_TRIGGER" and sent[0].time_usec == 0


def test_no_frames_before_the_request(wire):
    cam = CameraParticipant(CameraConfig(), seed=1)
    got = run_ticks(cam, wire, 0.0, 0.3)
    assert {m.get_type() for m in got} == {"HEARTBEAT"}
    hb = got[0]
    assert hb.type == mavlink.MAV_TYPE_CAMERA and hb.get_srcComponent() == 100


def test_camera_information_on_request_message(wire):
    cfg = CameraConfig(width_px=640, height_px=480, hfov_deg=90.0)
    cam = CameraParticipant(cfg, seed=1)
    req = mavlink.MAVLink_command_long_message(1, 100, 512, 0, 259.0, 0, 0, 0, 0, 0, 0)
    wire.to_camera(cam, [req])
    ack, info = wire.received(2)
    assert (
        ack.get_type() == "COMMAND_ACK" and ack.command == 512 and ack.result == mavlink.MAV_RESULT_ACCEPTED
    )
    assert (ack.target_system, ack.target_component) == (1, 191)
    assert info.get_type() == "CAMERA_INFORMATION" and info.get_srcComponent() == 100
    assert (info.resolution_h, info.resolution_v) == (640, 480)
    fx = info.focal_length / info.sensor_size_h * info.resolution_h
    assert fx == pytest.approx(320.0, rel=1e-6)


def test_other_commands_get_unsupported_and_nan_params_are_tolerated(wire):
    cam = CameraParticipant(CameraConfig(), seed=1)
    nan = float("nan")
    cmds = [
        mavlink.MAVLink_command_long_message(1, 100, 2000, 0, 0, 0, 0, 0, 0, 0, 0),  # IMAGE_START_CAPTURE
        mavlink.MAVLink_command_long_message(1, 100, 512, 0, nan, nan, nan, nan, nan, nan, nan),
        mavlink.MAVLink_command_long_message(1, 100, 512, 0, 33.0, 0, 0, 0, 0, 0, 0),  # not ours
    ]
    wire.to_camera(cam, cmds)
    acks = wire.received(3)
    assert [(a.command, a.result) for a in acks] == [(2000, 3), (512, 3), (512, 3)]
    # a command for another component is not ours to answer, nor an unknown broadcast one
    assert cam.handle(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)) is None
    assert cam.handle(mavlink.MAVLink_command_long_message(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0)) == []
    info = cam.handle(mavlink.MAVLink_command_long_message(1, 0, 512, 0, 259.0, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in info] == ["COMMAND_ACK", "CAMERA_INFORMATION"]


def test_drop_probability_skips_frames_but_not_their_numbers(wire):
    cam = CameraParticipant(CameraConfig(drop_probability=0.5, latency_s=0.0), seed=7)
    wire.to_camera(cam, [request_stream()])
    got = run_ticks(cam, wire, 0.0, 2.0)
    seqs = [m.seq for m in got if m.get_type() == "CAMERA_TRIGGER"]
    assert cam.counters.exposed == 61 and cam.counters.dropped == 61 - len(seqs)
    assert 15 < len(seqs) < 46 and seqs == sorted(seqs) and seqs[-1] > len(seqs)
    again = CameraParticipant(CameraConfig(drop_probability=0.5, latency_s=0.0), seed=7)
    again.handle(request_stream())
    seqs2 = [
        m.seq
        for k in range(201)
        for m in again.on_tick(k * 0.01, world())
        if m.get_type() == "CAMERA_TRIGGER"
    ]
    assert seqs2 == seqs  # seeded


def test_jpeg_carries_frame_number_exposure_and_crc():
    img = np.full((48, 64), 100, np.uint8)
    data = encode_jpeg(img, 60, 42, 1_234_567)
    assert data[:4] == b"\xff\xd8\xff\xfe"
    (seg_len,) = struct.unpack(">H", data[4:6])
    tag, seq, t_us, crc = struct.unpack("<4sIQI", data[6 : 4 + seg_len])
    assert (tag, seq, t_us) == (b"DLK1", 42, 1_234_567)
    assert zlib.crc32(data[4 + seg_len :]) == crc
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE).shape == (48, 64)


def test_the_stream_is_deterministic_whatever_the_render_thread_does():
    """Frames are rendered on a worker thread; what is sent, and when, depends only on the inputs."""

    def run():
        cam = CameraParticipant(CameraConfig(latency_s=0.03, drop_probability=0.2), seed=3)
        cam.handle(request_stream())
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
        out = []
        for k in range(40):
            for m in cam.on_tick(k * 0.01, world(1.0 + 0.05 * k)):
                out.append((k, m.pack(mav)))
                mav.seq = (mav.seq + 1) % 256
        cam.close()
        return out

    a, b = run(), run()
    assert len(a) > 100 and a == b


def test_an_unusable_pose_costs_a_frame_not_the_tick():
    cam = CameraParticipant(CameraConfig(latency_s=0.0), seed=1)
    cam.handle(request_stream())
    bad = SimpleNamespace(
        vehicle=SimpleNamespace(p_ned_m=(0.0, 0.0, -2.0), q_wxyz=(float("nan"), 0.0, 0.0, 0.0)),
        platform=SimpleNamespace(p_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.0),
    )
    out = cam.on_tick(0.0, bad)
    assert [m.get_type() for m in out] == ["HEARTBEAT"]
    assert cam.counters.bad_pose == 1
    good = cam.on_tick(0.04, world())
    assert good[0].get_type() == "CAMERA_TRIGGER" and good[0].seq == 1
    cam.close()


@pytest.mark.parametrize("signed", [False, True])
def test_prelaid_chunks_pack_to_pymavlinks_own_bytes(signed):
    """EncapsulatedChunk only lays its payload out early: every frame on the wire is byte for byte
    what pymavlink's own ENCAPSULATED_DATA gives (link sequence, ids, zero-trailing truncation,
    CRC, signature), and it parses back to the same seqnr and data."""
    rng = np.random.default_rng(12)
    payloads = [bytes(253), b"\x07" + bytes(252), bytes(252) + b"\x01"]
    payloads += [rng.integers(0, 256, 253, dtype=np.uint8).tobytes() for _ in range(4)]
    payloads += [rng.integers(0, 256, 90, dtype=np.uint8).tobytes() + bytes(163)]  # a last chunk
    mine, stock = (mavlink.MAVLink(None, srcSystem=1, srcComponent=100) for _ in range(2))
    if signed:
        for m in (mine, stock):
            m.signing.secret_key = bytes(range(32))
            m.signing.sign_outgoing = True
            m.signing.timestamp = 1_000_000
    rx = mavlink.MAVLink(None)
    for k, data in enumerate(payloads):
        for seqnr in (0, 1, 255, 256, 65535):
            mine.seq = stock.seq = (37 * k + seqnr) % 256
            ours = EncapsulatedChunk(seqnr, data).pack(mine)
            assert ours == mavlink.MAVLink_encapsulated_data_message(seqnr, list(data)).pack(stock)
            (back,) = rx.parse_buffer(ours)
            assert (back.seqnr, bytes(back.data)) == (seqnr, data)
    # MAVLink 1 framing (untruncated payload) goes through pymavlink's own path
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    assert EncapsulatedChunk(3, payloads[1]).pack(
        v1, force_mavlink1=True
    ) == mavlink.MAVLink_encapsulated_data_message(3, list(payloads[1])).pack(ref, force_mavlink1=True)


def test_frames_are_grey_huffman_optimised_jpegs():
    """One component (no chroma), optimised Huffman tables: fewer bytes, the very same pixels."""
    rng = np.random.default_rng(2)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640), dtype=np.uint8), (0, 0), 3.0)
    data = encode_jpeg(img, 40, 0, 0)
    plain = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 40])[1].tobytes()
    assert len(data) < 0.95 * len(plain)
    a = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    b = cv2.imdecode(np.frombuffer(plain, np.uint8), cv2.IMREAD_UNCHANGED)
    assert a.ndim == 2 and np.array_equal(a, b)
    sof = data.index(b"\xff\xc0", 4 + struct.unpack(">H", data[4:6])[0])  # baseline, after DLK1
    assert data[sof + 9] == 1  # number of components in the frame header


def test_the_scene_is_built_in_the_background_but_a_bad_pad_is_refused_at_once():
    from sitl.camera import SceneGeometry, make_scene

    with pytest.raises(ValueError, match="does not fit on the deck"):
        CameraParticipant(CameraConfig(), SceneGeometry(deck_length_m=1.0, deck_width_m=1.0), seed=1)
    cam = CameraParticipant(CameraConfig(), seed=4)
    try:
        ref = make_scene(CameraConfig(), SceneGeometry(), seed=4)
        assert np.array_equal(cam.scene.ground_levels[0], ref.ground_levels[0])
        assert np.array_equal(cam.scene.noise_pos[1], ref.noise_pos[1])
    finally:
        cam.close()
