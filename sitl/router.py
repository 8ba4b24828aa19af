"""Which link a frame goes out on and where a received one goes; the links' impairment.

The pure part decides:

- :func:`carries`: whose messages a link carries.  The autopilot's telemetry goes on the
  offboard and GCS links (never on the platform's own link); a tick participant's messages go
  on the offboard link (the platform system's only when it has no link of its own), on the
  platform link only if it is the platform system, and on the GCS link only if it says
  ``gcs = True``.
- :func:`route`: where a received message goes (:class:`Route`).  The platform's own link
  carries the platform system only (it takes no commands); a HEARTBEAT is the shell's (a
  ground station's marks its link and system); a message for another system goes to the
  participant with that address, or is refused; one for another component of this system
  goes to the participants with that component id (no such component: silence, as PX4);
  broadcasts (target component 0) and the image-stream request (DATA_TRANSMISSION_HANDSHAKE,
  which has no target fields) go to this system's participants and then to the autopilot;
  everything else to the autopilot.

:class:`Impairment` is the imperative part: link impairment in sim time (sitl/netem.py) on
both directions of the offboard link and of the platform's own link, the datagrams it holds
and the release of those whose delay has ended (docs/CONTRACTS.md "Lockstep").
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sitl.effects import Event, bad_input
from sitl.link import LinkName, Received, UdpLink
from sitl.mav import mavlink
from sitl.netem import Direction, Held, NetemConfig, NetemPath
from sitl.platform_system import PlatformSystem

#: This system's id (the autopilot is 1/1; the camera 1/100).
OWN_SYSID = 1
#: The platform system's id (sitl/platform_system.py).
PLATFORM_SYSID = PlatformSystem.sysid
#: The links that are impaired, with their netem stream numbers.
IMPAIRED_LINKS = (LinkName.OFFBOARD, LinkName.PLATFORM)

Address = tuple[int, int]


def carries(link: LinkName, sysid: int, *, gcs: bool, own_platform_link: bool) -> bool:
    """Does ``link`` carry the messages of the participant ``sysid`` (``gcs``: it asks for the
    GCS link too)?  ``own_platform_link``: the platform system has a link of its own."""
    is_platform = sysid == PLATFORM_SYSID
    if link is LinkName.PLATFORM:
        return is_platform
    if link is LinkName.OFFBOARD:
        return not (own_platform_link and is_platform)
    return gcs


def carries_telemetry(link: LinkName) -> bool:
    """Does ``link`` carry the autopilot's streams?  Not the platform's own link."""
    return link is not LinkName.PLATFORM


@dataclass(frozen=True, slots=True)
class Route:
    """Where one received message goes."""

    #: indices of the tick participants it is handed to, in order
    participants: tuple[int, ...] = ()
    #: the autopilot's handlers see it (commands, setpoints, the protocol services)
    autopilot: bool = False
    #: a HEARTBEAT: the shell notes who sent it, nothing handles it
    heartbeat: bool = False
    #: refused (a ``BAD_INPUT`` event), handed to no one
    refused: Event | None = None


def route(link: LinkName, msg: mavlink.MAVLink_message, participants: Sequence[Address]) -> Route:
    """Where ``msg``, received on ``link``, goes; ``participants``: their (sysid, compid)."""
    if link is LinkName.PLATFORM:
        return Route(participants=_with_sysid(participants, PLATFORM_SYSID))
    mtype = msg.get_type()
    if mtype == "HEARTBEAT":
        return Route(heartbeat=True)
    target_sys = getattr(msg, "target_system", None)
    target_comp = getattr(msg, "target_component", None)
    if target_sys is not None and target_sys not in (0, OWN_SYSID):
        for i, (sysid, compid) in enumerate(participants):
            if sysid == target_sys and target_comp in (0, compid):
                return Route(participants=(i,))
        return Route(refused=bad_input("message for another system", msg=mtype, target_system=target_sys))
    if target_comp is not None and target_comp not in (0, 1):
        return Route(
            participants=tuple(
                i
                for i, (sysid, compid) in enumerate(participants)
                if sysid == OWN_SYSID and compid == target_comp
            )
        )
    broadcast = target_comp == 0 or (target_sys is None and mtype == "DATA_TRANSMISSION_HANDSHAKE")
    return Route(participants=_with_sysid(participants, OWN_SYSID) if broadcast else (), autopilot=True)


def _with_sysid(participants: Sequence[Address], sysid: int) -> tuple[int, ...]:
    return tuple(i for i, (s, _) in enumerate(participants) if s == sysid)


class Impairment:
    """The impaired links' held datagrams, both ways, released on the sim clock.

    Outgoing: the impaired links hand each packed datagram to their ``egress``, which holds it
    until its delay ends; the last datagram of a send may carry a tag (``tag_of()``: the
    offboard ATTITUDE that ends the tick), and ``on_tagged_left(tag, overtaken)`` is called when
    that datagram reaches the socket, ``overtaken`` if a datagram packed after it left first (a
    signing peer would refuse it).  Incoming: :meth:`arrived` takes a datagram's frames and
    returns those due now.  Without ``[link]`` impairment it holds nothing and passes everything on.

    ``at_tick_end`` (the lockstep with a barrier, sitl/clock.py): what is sent leaves only at
    :meth:`release_outgoing`, which the loop calls once a tick after its sends, so that a tick's
    datagrams leave together, the platform link's before the offboard link's (a client reads its
    platform connection before each autopilot datagram), and nothing leaves while the loop reads.
    Otherwise a datagram whose delay is zero leaves as it is sent.
    """

    def __init__(
        self,
        cfg: NetemConfig,
        seed: int,
        links: Mapping[LinkName, UdpLink],
        now_us: Callable[[], int],
        tag_of: Callable[[], Any],
        on_tagged_left: Callable[[Any, bool], None],
        at_tick_end: bool = False,
    ) -> None:
        self._links = links
        self._at_tick_end = at_tick_end
        self._now_us = now_us
        self._tag_of = tag_of
        self._on_tagged_left = on_tagged_left
        self._out: dict[LinkName, NetemPath] = {}
        self._in: dict[LinkName, NetemPath] = {}
        self._released_order: dict[LinkName, int] = {}  # per link: the latest packed one out
        if not cfg.active:
            return
        for stream, name in enumerate(IMPAIRED_LINKS):
            if name in links:
                self._out[name] = NetemPath(cfg, seed, stream, Direction.OUT)
                self._in[name] = NetemPath(cfg, seed, stream, Direction.IN)
                links[name].egress = self._egress_for(name)

    def _egress_for(self, name: LinkName) -> Callable[[bytes, bool], None]:
        path = self._out[name]

        def egress(data: bytes, final: bool) -> None:
            tag = self._tag_of() if final and name is LinkName.OFFBOARD else None
            path.submit(self._now_us(), data, tag)
            if not self._at_tick_end:
                self._flush_out(name)

        return egress

    def release_outgoing(self) -> dict[LinkName, Held]:
        """Send the held datagrams whose delay has ended, link by link in the links' order (the
        platform's own link first); the last one each link sent (none: not in the dict)."""
        last: dict[LinkName, Held] = {}
        for name in self._links:
            if name in self._out:
                held = self._flush_out(name)
                if held is not None:
                    last[name] = held
        return last

    def _flush_out(self, name: LinkName) -> Held | None:
        link = self._links[name]
        held = None
        for held in self._out[name].due(self._now_us()):
            link.transmit(held.payload)
            latest = self._released_order.get(name, -1)
            overtaken = held.order < latest
            self._released_order[name] = max(held.order, latest)
            if held.tag is not None:
                self._on_tagged_left(held.tag, overtaken)
        return held

    def arrived(self, name: LinkName, frames: Iterable[Received]) -> list[Received]:
        """One datagram's frames arrived now: those due now (all of them on a perfect link)."""
        path = self._in.get(name)
        if path is None:
            return list(frames)
        now = self._now_us()
        path.submit(now, tuple(frames))
        return [rx for held in path.due(now) for rx in held.payload]

    def release_incoming(self) -> list[Received]:
        """The held frames whose delay has ended, in delivery order."""
        now = self._now_us()
        return [rx for path in self._in.values() for held in path.due(now) for rx in held.payload]

    def counters(self) -> dict[str, dict[str, int]]:
        """Per impaired link and direction (``offboard_out``, ...): what the model did."""
        return {
            f"{name.value}_{d}": path.counters.as_dict()
            for d, paths in (("out", self._out), ("in", self._in))
            for name, path in paths.items()
        }
