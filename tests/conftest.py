"""Test-suite settings shared by every test file."""

from __future__ import annotations

import os

from hypothesis import Phase, settings

# scripts/mutation_check.py sets HYPOTHESIS_PROFILE=mutation: it only needs to know *whether* a
# property fails, so the (slow) shrinking of the counterexample is skipped there.
settings.register_profile("mutation", phases=(Phase.explicit, Phase.reuse, Phase.generate))
if os.environ.get("HYPOTHESIS_PROFILE"):
    settings.load_profile(os.environ["HYPOTHESIS_PROFILE"])


# ---------------------------------------------------------------- the fast lane
# `pytest -m "not slow"` leaves out, consistently, every test that
#   * starts a process (the SITL, the companion, mavsdk_server, the missions CLI), or
#   * flies a whole mission (take-off or homing through touchdown), in process or over UDP.
# Marked here, by one rule, so that the test files need no decorators (and new tests of these kinds
# are caught by the source checks below).
import inspect  # noqa: E402

import pytest  # noqa: E402

#: files whose every test starts processes (directly or through a fixture)
_PROCESS_FILES = (
    "tests/companion/test_daemon.py",
    "tests/sitl/test_mavsdk.py",
    "tests/missions/test_cli.py",
    "tests/test_benchmarks.py",
    "tests/e2e/",
)
#: whole flights over the SITL's UDP links, in process (tests/sitl/test_lockstep.py)
_FLIGHT_TESTS = (
    "test_takeoff_hold_land_and_auto_disarm_over_the_wire",
    "test_rtl_returns_home_and_lands",
    "test_two_lockstep_runs_give_identical_truth_logs",
    "test_a_lockstep_run_with_loss_and_latency_finishes_and_is_reproducible",
    "test_with_latency_the_sitl_runs_ahead_and_a_command_takes_the_round_trip",
    "test_land_auth_follows_the_schedule_at_5_hz",
    "test_an_attitude_or_answer_lost_outside_the_sitl_is_resent_and_changes_nothing",
)


def _is_slow(item: pytest.Item) -> bool:
    path = item.path.as_posix()
    if any(p in path for p in _PROCESS_FILES):
        return True
    name = getattr(item, "originalname", item.name)
    if name in _FLIGHT_TESTS:
        return True
    fn = getattr(item, "function", None)
    try:
        src = inspect.getsource(fn) if fn is not None else ""
    except (OSError, TypeError):
        src = ""
    if "subprocess." in src or "Popen(" in src:
        return True
    # tests/companion/test_flight_closed_loop.py: its fly() is a whole closed-loop flight
    if path.endswith("tests/companion/test_flight_closed_loop.py"):
        return "paper_flight" in getattr(item, "fixturenames", ()) or "fly(" in src
    return False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _is_slow(item) and "slow" not in item.keywords:
            item.add_marker(pytest.mark.slow)


# ---------------------------------------------------------------- the compiled physics
@pytest.fixture(scope="session", autouse=True)
def _compiled_physics_in_the_cache():
    """Compile sitl/kernel.py's kernels into numba's on-disk cache before any test starts a SITL.

    A real-time SITL compiles its physics steps (``[sitl] physics_kernel = "auto"``); on a fresh
    checkout the first such start compiles for seconds, which a test's bounded wait for the
    first HEARTBEAT must not have to absorb. Later starts load the cache (~0.2 CPU-s)."""
    from sitl import kernel
    from sitl.config import PhysicsConfig
    from sitl.world import make_world

    kernel.warm_up(make_world(PhysicsConfig(), compiled=True))
