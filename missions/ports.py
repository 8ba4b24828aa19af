"""UDP port blocks for parallel flights: each flight owns a block that no other flight can get.

Rule (docs/CONTRACTS.md, "Port blocks"): the ports 20000-32759 (below Linux's ephemeral range,
32768-60999, so the kernel never hands one of them to an unrelated ``bind(0)``) are cut into
blocks of :data:`BLOCK_SIZE` consecutive ports; block ``b`` is ports ``20000 + 8 b`` to
``20000 + 8 b + 7``.  A flight owns block ``b`` while it holds an exclusive ``flock`` on the
file ``<tmp>/deckland-ports/<b>.lock`` and every port of the block could be bound on 127.0.0.1
when it took the lock.  The search starts at a block picked from the process id (so that
concurrent workers rarely try the same one) and walks on.  The lock is released when the
flight ends, or by the kernel when its process dies: a crashed worker never leaks a block.
On one machine every worker process, local pool or Dask, shares ``<tmp>``; across machines
the flights are on different loopbacks and cannot meet.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

FIRST_PORT = 20000
BLOCK_SIZE = 8
N_BLOCKS = (32768 - FIRST_PORT) // BLOCK_SIZE  # 1595 blocks, the last ends at 32759


@dataclass(frozen=True, slots=True)
class PortBlock:
    """The ports of one flight: four used today, the rest of the block held in reserve."""

    index: int

    @property
    def first(self) -> int:
        return FIRST_PORT + BLOCK_SIZE * self.index

    @property
    def ports(self) -> tuple[int, ...]:
        return tuple(range(self.first, self.first + BLOCK_SIZE))

    @property
    def offboard_port(self) -> int:  # the companion listens here, the SITL sends to it
        return self.first

    @property
    def gcs_port(self) -> int:  # the SITL's GCS link sends here
        return self.first + 1

    @property
    def sitl_offboard_port(self) -> int:  # the SITL binds its offboard link here
        return self.first + 2

    @property
    def sitl_gcs_port(self) -> int:  # the SITL binds its GCS link here
        return self.first + 3

    @property
    def spare_port(self) -> int:  # for a tool of the runner (e.g. a rogue sender's own address)
        return self.first + 4

    @property
    def platform_port(self) -> int:  # the platform's own link (RunOptions.platform_link)
        return self.first + 5


def _lock_dir() -> Path:
    d = Path(tempfile.gettempdir()) / "deckland-ports"
    d.mkdir(exist_ok=True)
    return d


def _bindable(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@contextlib.contextmanager
def port_block(start: int | None = None) -> Iterator[PortBlock]:
    """Hold a free block for the ``with`` body; raises ``RuntimeError`` when none is free."""
    first = (os.getpid() * 7) % N_BLOCKS if start is None else start % N_BLOCKS
    d = _lock_dir()
    for i in range(N_BLOCKS):
        b = (first + i) % N_BLOCKS
        fd = os.open(d / f"{b}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        block = PortBlock(b)
        if not all(_bindable(p) for p in block.ports):
            os.close(fd)  # someone outside the rule uses one of its ports: skip the block
            continue
        try:
            yield block
        finally:
            os.close(fd)  # closing the descriptor releases the lock
        return
    raise RuntimeError(f"no free UDP port block among {N_BLOCKS} in {FIRST_PORT}-32767 (see {d})")
