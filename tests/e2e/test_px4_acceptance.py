"""Acceptance of issue 8.3: the companion flies PX4's inner loop, with link latency (docs/GAINS.md).

Every bundled mission, 3 seeds, on the ``px4-sih`` airframe with the PX4-structured rate loop
(``rate_controller = "px4"``), in lockstep with the ``[link]`` one-way latency applied in
simulated time (so each flight is reproducible):

- 50 ms: every mission ends as it must (lands within the acceptance bounds of test_missions.py;
  ``no-auth`` orbits), the tilt stays <= 25 deg during the first 3 s of OFFBOARD, and the tilt
  oscillation while tracking the deck (ORBIT and DESCENT) is <= 3 deg RMS;
- 100 ms: it ends safe: landed or holding, never a CRASH.

The flights are independent processes (SITL + companion each), so they fly in parallel in the
campaign's own process pool (missions/campaign.py ``run_campaign``: one worker per core, each run on
its own UDP port block), rather than pytest-xdist: one pool for the whole matrix keeps every core
busy without a plugin, and the tests below only read the finished run folders.

The companion is told the airframe it flies, as a user configures it for a vehicle: ``[companion]
mass_kg`` and the drag of ``[companion.intercept]`` from SIH's SIH_MASS and SIH_KDV (the intercept's
top speed and the drag feed-forward come from them; with the paper airframe's drag assumed, the
intercept aims at 13.5 m/s on an airframe whose drag caps it at 6.9 m/s).

The two fast decks (``FAST_DECKS``) fly 100 s instead of their 50 s: SIH's drag leaves the chase
about 1.2 m/s of closing speed at the intercept's cruise (0.9 of the 6.9 m/s top speed at 35 deg,
against the deck's 5 m/s), and PX4's take-off hands over with the deck some 55 m ahead: about 45 s
of chase, then homing and descent. The bounds they are judged by are unchanged.

The paper's constant disturbance torque (0.2 N m per axis) exceeds the SIH airframe's yaw authority
(SIH_Q_MAX 0.1 N m per rotor: at most 2 x 0.1 x 0.98 = 0.196 N m with the collective held at
hover): on px4-sih it spins the vehicle at ~2.4 rad/s whatever the controllers do. The yaw torque
is therefore scaled by the airframes' yaw authorities (the paper's 0.2 N m is 37 % of its
airframe's 0.54 N m; 37 % of SIH's is 0.07 N m); forces and roll/pitch torques stay as printed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from missions.campaign import FlightSpec, mission_ref, run_campaign
from missions.score import read_events, read_table
from sitl.config import SIH_AIRFRAME

pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]

ROOT = Path(__file__).resolve().parents[2]
#: the seven missions issue 8 names. The envelope missions (turn-10ms, accel-12ms, figure8-6ms,
#: chase-10ms) are out of this airframe's reach: SIH's drag (1 N/(m/s) on 1 kg) caps its speed at
#: 6.9 m/s at a 35 deg tilt, below their 6-12 m/s decks plus the manoeuvre (docs/GAINS.md, "Drag")
BUNDLED = ("paper", "paper-tv", "line-5ms", "turn-5ms", "stop-and-go", "no-auth", "auth-withdrawn")
MISSIONS = tuple(ROOT / "missions" / f"{name}.toml" for name in BUNDLED)
#: the decks at 5 m/s: SIH's drag (1 N/(m/s) on 1 kg) needs 27 deg of steady tilt to follow them and
#: caps the speed at 6.9 m/s at 35 deg (docs/GAINS.md, "Drag")
FAST_DECKS = frozenset({"line-5ms", "turn-5ms"})
SEEDS = (1, 2, 3)
LATENCIES_S = (0.05, 0.10)
ENTRY_WINDOW_S = 3.0
ENTRY_TILT_MAX_DEG = 25.0
HOVER_RMS_MAX_DEG = 3.0
#: yaw torque of the paper's constant disturbance scaled to the SIH airframe's yaw authority (docstring)
SIH_YAW_TORQUE_N_M = 0.07


#: the drag-limited chase of a 5 m/s deck on SIH needs this long (module docstring)
FAST_DECK_DURATION_S = 100.0


def px4_sih_patch(latency_s: float, doc_disturbance: dict, mission: str = "") -> dict:
    vehicle = {k: (list(v) if isinstance(v, tuple) else v) for k, v in SIH_AIRFRAME.items()}
    patch = {
        "vehicle": {"airframe": "px4-sih", **vehicle},
        "autopilot": {"rate_controller": "px4"},
        "link": {"latency_s": latency_s},
        "companion": {  # the airframe the companion assumes (module docstring)
            "mass_kg": SIH_AIRFRAME["mass_kg"],
            "intercept": {
                "drag_linear_n_per_m_s": SIH_AIRFRAME["drag_linear_n_per_m_s"],
                "drag_quadratic_n_per_m2_s2": SIH_AIRFRAME["drag_quadratic_n_per_m2_s2"],
            },
        },
    }
    if mission in FAST_DECKS:
        patch["mission"] = {"duration_s": FAST_DECK_DURATION_S}
    torque = doc_disturbance.get("torque_frd_n_m", [0.2, 0.2, 0.2])
    patch["disturbances"] = {"torque_frd_n_m": [torque[0], torque[1], min(torque[2], SIH_YAW_TORQUE_N_M)]}
    return patch


def tilt_deg(truth: dict[str, np.ndarray]) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.cos(truth["roll_rad"]) * np.cos(truth["pitch_rad"]), -1.0, 1.0)))


def offboard_entry_t_s(events: list[dict]) -> float | None:
    return next((e["t_s"] for e in events if e.get("kind") == "MODE" and e.get("mode") == "OFFBOARD"), None)


def entry_tilt_deg(run: Path) -> float:
    """The largest tilt in the first ENTRY_WINDOW_S of OFFBOARD (the SITL's truth)."""
    truth, t0 = read_table(run / "truth.csv"), offboard_entry_t_s(read_events(run / "events.jsonl"))
    assert t0 is not None, "never in OFFBOARD"
    t = truth["t_s"]
    return float(tilt_deg(truth)[(t >= t0) & (t <= t0 + ENTRY_WINDOW_S)].max())


def hover_oscillation_rms_deg(run: Path, phases=("ORBIT", "DESCENT")) -> float | None:
    """RMS of roll and pitch about their 1 s moving mean while the companion tracks the deck.

    The moving mean is the attitude the manoeuvre needs (following the platform's accelerations);
    what is left is oscillation. None when those phases last less than 3 s."""
    ctrl, truth = read_table(run / "controller.csv"), read_table(run / "truth.csv")
    t_c = ctrl["t_s"][np.isin(ctrl["phase"], phases)]
    if len(t_c) < 300:
        return None
    t = truth["t_s"]
    keep = (t >= t_c[0]) & (t <= t_c[-1])
    k = 100  # 1 s at the 100 Hz of truth.csv
    dev2 = np.zeros(keep.sum() - 2 * k)
    for col in ("roll_rad", "pitch_rad"):
        x = truth[col][keep]
        dev2 += ((x - np.convolve(x, np.ones(k) / k, mode="same"))[k:-k]) ** 2
    return math.degrees(math.sqrt(float(dev2.mean())))


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict[tuple[str, int, float], tuple[dict, Path]]:
    """Fly the whole matrix once, in parallel; (mission, seed, latency) -> (summary, run folder)."""
    from missionfile import load

    out = tmp_path_factory.mktemp("px4-acceptance")
    specs, index = [], {}
    for path in MISSIONS:
        ref = mission_ref(path)
        dist = load(path).doc.get("disturbances", {})
        for latency in LATENCIES_S:
            for seed in SEEDS:
                tag = f"px4-sih-{round(latency * 1000)}ms"
                spec = FlightSpec(
                    mission=ref.name, mission_source=ref.source, mission_text=ref.text,
                    controller=ref.default_controller, seed=seed, patch=px4_sih_patch(latency, dist, ref.name),
                    scenario=tag,
                )  # fmt: skip
                specs.append(spec)
                index[spec.key] = (ref.name, seed, latency)
    result = run_campaign(specs, out, progress=False, figures=False)
    flown = {}
    for s in result.summaries:
        key = f"{s['mission']}-{s['scenario']}-{s['controller']}-s{s['seed']}"
        flown[index[key]] = (s, out / "flights" / key)
    return flown


def _expect(mission: Path) -> str:
    from missions.scenario import load_scenario

    return load_scenario(mission).expect


CASES = [(p.stem, seed) for p in MISSIONS for seed in SEEDS]
#: measured misses at 50 ms, open in issue 8: flown and reported every run. None since the rate
#: disturbance observer (docs/GAINS.md "px4-sih at 50 ms: a rate disturbance observer"): paper-tv's
#: 0.5 Hz disturbance torque through PX4's slower rate loop was a 3.3-3.6 deg RMS wobble and landed
#: at |v_h| 0.36-0.40 m/s on seeds 2-3
KNOWN_MISSES_50: dict[str, str] = {}


def with_known_misses(misses: dict[str, str]) -> list:
    """CASES, those of the missions in ``misses`` marked as expected (not strict) failures."""
    return [
        pytest.param(m, seed, marks=pytest.mark.xfail(reason=misses[m], strict=False))
        if m in misses
        else (m, seed)
        for m, seed in CASES
    ]


CASES_50 = with_known_misses(KNOWN_MISSES_50)


@pytest.mark.parametrize(("mission", "seed"), CASES_50)
def test_with_50_ms_latency_every_mission_ends_as_it_must_gently_and_without_oscillation(
    flights, mission, seed
):
    s, run = flights[(mission, seed, 0.05)]
    if _expect(ROOT / "missions" / f"{mission}.toml") == "LANDED":
        assert s["outcome"] == "LANDED", s.get("crash_reason") or s["outcome"]
        assert s["pad_distance_m"] <= 0.15
        assert abs(s["touchdown_v_z_m_s"]) <= 0.5
        assert s["touchdown_v_h_m_s"] <= 0.3
        assert s["max_tilt_deg"] <= 35.0
    else:
        assert s["passed"], s["outcome"]
    assert entry_tilt_deg(run) <= ENTRY_TILT_MAX_DEG
    rms = hover_oscillation_rms_deg(run)
    assert rms is not None and rms <= HOVER_RMS_MAX_DEG


#: measured misses at 100 ms, open in issue 8: flown and reported every run. None since the contact
#: test leads by the round trip (docs/GAINS.md "px4-sih at 100 ms"): line-5ms used to bounce off the
#: deck (the thrust cut reached SIH's motors 100 ms + SIH_T_TAU after the contact)
KNOWN_MISSES_100: dict[str, str] = {}
CASES_100 = with_known_misses(KNOWN_MISSES_100)


@pytest.mark.parametrize(("mission", "seed"), CASES_100)
def test_with_100_ms_latency_every_mission_ends_safe(flights, mission, seed):
    s, run = flights[(mission, seed, 0.10)]
    assert s["outcome"] != "CRASHED", s.get("crash_reason")
    assert s["outcome"] in ("LANDED", "TIMEOUT", "ABORTED")
    truth = read_table(run / "truth.csv")
    assert truth["armed"][-1] == 0 or truth["contact"][-1] == "none" or s["outcome"] == "LANDED", (
        "ended neither landed nor holding in the air"
    )
