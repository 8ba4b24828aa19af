"""Configuration of the SITL's PX4-like autopilot shell: ``[autopilot]``, ``[link]``, ``[sitl]``.

Each table binds to one frozen dataclass with :func:`missionfile.bind`; the defaults are
PX4 1.16's (docs/PX4-BEHAVIOUR.md) and ``missions/paper.toml``'s values.  A bad value
raises ``ValueError`` naming the key, which ``bind`` turns into a ``MissionFileError`` naming
the file and the table.  Keys written in capitals are PX4 parameter names: the same values are
readable and settable at run time through the parameter protocol (sitl/params.py).
"""

from __future__ import annotations

import enum
import ipaddress
import math
from dataclasses import dataclass, field

from missionfile import Mission, bind
from sitl.netem import NETEM_KEYS, NetemConfig


class OffboardLossAction(enum.IntEnum):
    """PX4's ``COM_OBL_RC_ACT`` values that the SITL flies (PX4 numbering)."""

    POSITION = 0  # position hold, the heartbeat shows POSCTL (PX4 1.16 default)
    RETURN = 3  # AUTO.RTL
    LAND = 4  # AUTO.LAND
    HOLD = 5  # AUTO.LOITER


class RateControllerKind(enum.Enum):
    """Which body-rate controller turns rate setpoints into torques (sitl/ratecontrol.py)."""

    PX4 = "px4"  # PX4 1.16's rate controller + control allocation, PX4's parameters (the default)
    PID = "pid"  # PX4-like PID with feed-forward and anti-windup
    PAPER46 = "paper46"  # the paper's torque law (46)


class PhysicsKernel(enum.Enum):
    """``[sitl] physics_kernel``: how the free-flight physics steps run; the floats are the same."""

    AUTO = "auto"  # compiled in real time, interpreted in lockstep (:func:`physics_compiled`)
    COMPILED = "compiled"  # numba (sitl/kernel.py): ~10x faster a tick, ~0.5-0.8 CPU-s more a start
    INTERPRETED = "interpreted"  # plain Python (no numba import)


def physics_compiled(kernel: PhysicsKernel, lockstep: bool) -> bool:
    """Whether the SITL compiles its physics steps (sitl/kernel.py).

    "auto" compiles in real time and not in lockstep.  A compiled start costs 0.5-0.8 CPU-s more
    (``import numba``, the cached kernels) and a tick about 0.2 ms less, so compiling pays after
    about 30-40 simulated seconds (docs/RESULTS.md, session 7).  A real-time SITL runs for as long
    as someone flies it, and a lighter tick is margin against a busy machine; a lockstep flight
    of the bundled missions lands in 20-30 s, where the start costs more than the ticks save.
    A long lockstep run (hours of sim time, the tick benchmark) asks for "compiled".
    """
    if kernel is PhysicsKernel.AUTO:
        return not lockstep
    return kernel is PhysicsKernel.COMPILED


def _check(cond: bool, key: str, reason: str) -> None:
    if not cond:
        raise ValueError(f"{key}: {reason}")


def _finite(key: str, value: float) -> None:
    _check(math.isfinite(value), key, f"must be finite (got {value!r})")


# ------------------------------------------------------------------------- [autopilot]
@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    """``[autopilot]``: commander behaviour (PX4 parameter names in capitals).

    - ``COM_OF_LOSS_T``: s without a setpoint in OFFBOARD before the offboard-loss failsafe.
    - ``COM_OBL_RC_ACT``: its action, PX4 numbering: 0 position hold (POSCTL), 3 return (AUTO.RTL),
      4 land, 5 hold.
    - ``COM_DISARM_LAND``: s landed before auto-disarm (<= 0: never).
    - ``COM_DISARM_PRFLT``: s armed on the ground without taking off before auto-disarm (<= 0: never).
    - ``MIS_TAKEOFF_ALT``: takeoff altitude above home when NAV_TAKEOFF gives none (NaN), m.
    - ``RTL_RETURN_ALT``: AUTO.RTL climbs to at least this altitude above home before it flies
      home and lands, m (PX4's default is 60 m; 5 m suits this test range).
    - ``MPC_THR_HOVER``: normalised hover thrust; absent = 1 / thrust_to_weight (0.5 by default).
    - OFFBOARD is accepted once one setpoint younger than ``COM_OF_LOSS_T`` has arrived, as on PX4
      (no stream length: the former ``offboard_stream_s`` rule was not PX4's).
    - ``arm_delay_s``: delay between the arm ACK and the armed state (PX4: 0.35-0.7 s).
    - ``rate_controller``: "px4" | "pid" | "paper46" (docs/PX4-INNER-LOOP.md); absent: the
      airframe's default (:func:`rate_controller_for`: px4 on "px4-sih", pid on "paper").
    """

    COM_OF_LOSS_T: float = 1.0
    COM_OBL_RC_ACT: int = 0
    COM_DISARM_LAND: float = 2.0
    COM_DISARM_PRFLT: float = 10.0
    MIS_TAKEOFF_ALT: float = 2.5
    RTL_RETURN_ALT: float = 5.0
    MPC_THR_HOVER: float | None = None
    arm_delay_s: float = 0.4
    rate_controller: RateControllerKind | None = None

    def __post_init__(self) -> None:
        _finite("COM_OF_LOSS_T", self.COM_OF_LOSS_T)
        _check(
            0.0 < self.COM_OF_LOSS_T <= 60.0,
            "COM_OF_LOSS_T",
            f"must be in (0, 60] s (got {self.COM_OF_LOSS_T})",
        )
        allowed = sorted(int(a) for a in OffboardLossAction)
        _check(
            self.COM_OBL_RC_ACT in allowed,
            "COM_OBL_RC_ACT",
            f"must be one of {allowed} (0 position hold, 3 return, 4 land, 5 hold; got {self.COM_OBL_RC_ACT})",
        )
        for key in ("COM_DISARM_LAND", "COM_DISARM_PRFLT"):
            _finite(key, getattr(self, key))
        _finite("MIS_TAKEOFF_ALT", self.MIS_TAKEOFF_ALT)
        _check(
            0.0 < self.MIS_TAKEOFF_ALT <= 100.0,
            "MIS_TAKEOFF_ALT",
            f"must be in (0, 100] m (got {self.MIS_TAKEOFF_ALT})",
        )
        _finite("RTL_RETURN_ALT", self.RTL_RETURN_ALT)
        _check(
            0.5 <= self.RTL_RETURN_ALT <= 200.0,
            "RTL_RETURN_ALT",
            f"must be in [0.5, 200] m (got {self.RTL_RETURN_ALT})",
        )
        if self.MPC_THR_HOVER is not None:
            _finite("MPC_THR_HOVER", self.MPC_THR_HOVER)
            _check(
                0.05 <= self.MPC_THR_HOVER <= 0.95,
                "MPC_THR_HOVER",
                f"must be in [0.05, 0.95] (got {self.MPC_THR_HOVER})",
            )
        _finite("arm_delay_s", self.arm_delay_s)
        _check(
            0.0 <= self.arm_delay_s <= 10.0, "arm_delay_s", f"must be in [0, 10] s (got {self.arm_delay_s})"
        )

    @property
    def loss_action(self) -> OffboardLossAction:
        return OffboardLossAction(self.COM_OBL_RC_ACT)


def rate_controller_for(cfg: AutopilotConfig, airframe: enum.Enum) -> RateControllerKind:
    """The rate law to fly: ``[autopilot] rate_controller`` when given, else the airframe's.

    "px4-sih" flies PX4's own loop.  The paper airframe keeps the pid law for now: with the px4
    law the companion's current gains land every bundled mission, but paper-tv's transient at
    the OFFBOARD entry reaches 36 deg of tilt (the acceptance bound is 35 deg; pid: 30 deg), so
    px4 there waits for the companion's gentler entry (issue 8.3).
    """
    if cfg.rate_controller is not None:
        return cfg.rate_controller
    return RateControllerKind.PX4 if airframe.value == "px4-sih" else RateControllerKind.PID


# ------------------------------------------------------------------------------ [link]
@dataclass(frozen=True, slots=True)
class LinkConfig:
    """``[link]``: the two UDP links, as PX4 SITL has them.

    The SITL binds ``bind_host:offboard_bind_port`` (14580) and sends to ``host:offboard_port``
    (14540, the offboard/API link with "onboard" rates), and binds ``gcs_bind_port`` (18570)
    and sends to ``host:gcs_port`` (14550, the GCS link with "normal" rates), both from boot.
    Once a datagram arrives on a link, the SITL answers to the address it came from.
    ``signing_key_hex`` (64 hex digits) enables MAVLink 2 signing: outgoing frames are signed
    and unsigned or badly signed incoming frames are dropped and counted.  ``signing_state_file``
    (a path, "" = none) keeps the signing stream table between runs, so that frames captured
    in an earlier run are refused as replays (docs/SIGNING.md).
    ``platform_port`` (0: none) puts the platform system (2/1) on a link of its own, sent to
    ``host:platform_port`` from ``platform_bind_port`` (0 = any free port), so that like a real
    PX4 only the autopilot and its components are on the offboard link.
    The link impairment keys of the same table (``latency_s``, ``jitter_s``,
    ``loss_probability``, ``duplicate_probability``, ``reorder_probability``,
    ``reorder_hold_s``) are :class:`sitl.netem.NetemConfig`'s.
    """

    host: str = "127.0.0.1"
    offboard_port: int = 14540
    gcs_port: int = 14550
    bind_host: str = "127.0.0.1"
    offboard_bind_port: int = 14580
    gcs_bind_port: int = 18570
    gcs_enabled: bool = True
    signing_key_hex: str = ""
    signing_state_file: str = ""
    platform_port: int = 0
    platform_bind_port: int = 0

    def __post_init__(self) -> None:
        for key in ("host", "bind_host"):
            value = getattr(self, key)
            try:
                ipaddress.ip_address(value)
            except ValueError:
                raise ValueError(f"{key}: must be an IP address such as 127.0.0.1 (got {value!r})") from None
        for key in ("offboard_port", "gcs_port"):
            value = getattr(self, key)
            _check(1 <= value <= 65535, key, f"must be a UDP port in [1, 65535] (got {value})")
        _check(
            0 <= self.platform_port <= 65535,
            "platform_port",
            f"must be a UDP port in [1, 65535], or 0 for the platform on the offboard link (got {self.platform_port})",
        )
        for key in ("offboard_bind_port", "gcs_bind_port", "platform_bind_port"):
            value = getattr(self, key)
            _check(0 <= value <= 65535, key, f"must be a UDP port in [0, 65535], 0 = any (got {value})")
        if self.signing_key_hex:
            try:
                key_bytes = bytes.fromhex(self.signing_key_hex)
            except ValueError:
                key_bytes = b""
            _check(len(key_bytes) == 32, "signing_key_hex", "must be 64 hex digits (a 32-byte key) or empty")

    @property
    def signing_key(self) -> bytes | None:
        return bytes.fromhex(self.signing_key_hex) if self.signing_key_hex else None


# ------------------------------------------------------------------------------ [sitl]
@dataclass(frozen=True, slots=True)
class SitlConfig:
    """``[sitl]``: the simulation loop.

    - ``physics_rate_hz``: integration rate (1 kHz).
    - ``control_rate_hz``: the autopilot tick (100 Hz); in lockstep the SITL waits for the
      companion's answer after every tick on which it sent ATTITUDE on the offboard link.
      The body-rate controller runs at every physics step (``sitl.world.advance_rate_controlled``).
    - ``lockstep_timeout_s``: wall-clock wait for that answer before the SITL gives up.
    - ``lockstep_resend_s``: wall-clock wait for that answer before the SITL sends the ATTITUDE
      again (a datagram lost outside the SITL; the companion answers a repeat idempotently).
    - ``realtime_resync_s``: in real time, a tick later than this restarts the schedule from now
      instead of running the missed ticks back to back (the sim clock slips; counted).
    - ``lockstep_spin_us``: poll for the answer without sleeping for this long before blocking
      (0: block at once).  Process wakeups cost 50-200 us on small VMs; spinning trades CPU
      for real-time factor when the client answers quickly.
    - ``lockstep_hold_heartbeat_s``: in lockstep, the wall-clock period of the HEARTBEATs sent
      while holding at t = 0 for a client (before the sim clock starts, so no flight sees it).
      A client started at the same moment may not be listening for the first one; at PX4's 1 Hz
      each start would idle up to a second (0.9 s of every campaign flight, docs/RESULTS.md).
    - ``duration_s``: sim time after which the SITL stops by itself (0 = run until stopped).
    - ``physics_kernel``: "auto" (the default: compiled in real time, interpreted in lockstep,
      :func:`physics_compiled`), "compiled" (numba, sitl/kernel.py) or "interpreted": the
      physics steps in free flight as one compiled call per tick, or in Python.  Both give the
      same floats bit for bit (a flight is byte-identical either way).
    - ``perf_counters``: time each phase of a tick on the main thread's CPU clock and report the
      means per tick in the STOP event (events.jsonl ``perf_us_per_tick``) and the log at
      ``-v`` (sitl/perf.py); off by default. It reads the clock six times a tick (a few us) and
      changes nothing in the flight.
    """

    physics_rate_hz: int = 1000
    control_rate_hz: int = 100
    lockstep_timeout_s: float = 10.0
    lockstep_resend_s: float = 0.5
    lockstep_spin_us: int = 0
    realtime_resync_s: float = 0.05
    lockstep_hold_heartbeat_s: float = 0.1
    duration_s: float = 0.0
    physics_kernel: PhysicsKernel = PhysicsKernel.AUTO
    perf_counters: bool = False

    def __post_init__(self) -> None:
        _check(
            100 <= self.physics_rate_hz <= 10000,
            "physics_rate_hz",
            f"must be in [100, 10000] (got {self.physics_rate_hz})",
        )
        _check(
            10 <= self.control_rate_hz <= self.physics_rate_hz
            and self.physics_rate_hz % self.control_rate_hz == 0,
            "control_rate_hz",
            f"must divide physics_rate_hz ({self.physics_rate_hz}) and be >= 10 (got {self.control_rate_hz})",
        )
        _check(
            1_000_000 % self.control_rate_hz == 0,
            "control_rate_hz",
            f"must divide 1e6 so that ticks fall on whole microseconds (got {self.control_rate_hz})",
        )
        _check(
            0 <= self.lockstep_spin_us <= 100_000,
            "lockstep_spin_us",
            f"must be in [0, 100000] us (got {self.lockstep_spin_us})",
        )
        _finite("lockstep_timeout_s", self.lockstep_timeout_s)
        _check(
            self.lockstep_timeout_s > 0.0,
            "lockstep_timeout_s",
            f"must be > 0 (got {self.lockstep_timeout_s})",
        )
        for key in ("lockstep_resend_s", "realtime_resync_s", "lockstep_hold_heartbeat_s"):
            value = getattr(self, key)
            _finite(key, value)
            _check(0.0 < value <= 60.0, key, f"must be in (0, 60] s (got {value})")
        _finite("duration_s", self.duration_s)
        _check(self.duration_s >= 0.0, "duration_s", f"must be >= 0 (got {self.duration_s})")

    @property
    def tick_us(self) -> int:
        return 1_000_000 // self.control_rate_hz

    @property
    def substeps(self) -> int:
        return self.physics_rate_hz // self.control_rate_hz


@dataclass(frozen=True, slots=True)
class ShellConfig:
    """The three shell tables together (``netem``: the impairment keys of ``[link]``)."""

    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    sitl: SitlConfig = field(default_factory=SitlConfig)
    netem: NetemConfig = field(default_factory=NetemConfig)


def load_shell(mission: Mission | None) -> ShellConfig:
    """Bind ``[autopilot]``, ``[link]`` and ``[sitl]`` (``None``: the defaults)."""
    return ShellConfig(
        autopilot=bind(mission, "autopilot", AutopilotConfig),
        link=bind(mission, "link", LinkConfig, allow=NETEM_KEYS),
        sitl=bind(mission, "sitl", SitlConfig),
        netem=bind(mission, "link", NetemConfig, allow=frozenset(LinkConfig.__dataclass_fields__)),
    )
