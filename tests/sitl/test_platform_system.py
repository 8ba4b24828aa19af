"""The platform system's schedule: the quick "nothing due" check agrees with the messages."""

from __future__ import annotations

import pytest

from sitl.config import load_physics
from sitl.platform import platform_state
from sitl.platform_system import PlatformSchedule, any_due, platform_messages
from sitl.telemetry import LocalGeodetic

pytestmark = pytest.mark.timeout(30)


def test_any_due_is_true_exactly_when_a_message_is_due() -> None:
    phys = load_physics(None)
    geo = LocalGeodetic(47.0, 8.0, 500.0)
    sched = PlatformSchedule()
    counts = {True: 0, False: 0}
    for k in range(350):  # 3.5 s of 100 Hz ticks
        t_us = k * 10_000
        plat = platform_state(phys.platform, t_us / 1e6)
        due = any_due(sched, t_us)
        sched, msgs = platform_messages(sched, t_us, plat, phys.platform, None, geo)
        assert due == bool(msgs), t_us
        counts[due] += 1
    assert counts == {True: 35, False: 315}  # due with the 10 Hz GPS (5 Hz and 1 Hz fall on its ticks)
