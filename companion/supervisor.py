"""The landing supervisor: the phases of the paper's Fig. 2 as an explicit state machine.

SEARCH     GPS rendezvous with the point on the sphere, (2), until the target is in sight;
HOMING     vision homing, (3), until the tracking error and relative speed stay small;
ORBIT      chi = 0: orbit (or hover-follow) on the sphere above the deck, (52);
DESCENT    chi = 1: inclination then range shrink toward the deck, (53);
TOUCHDOWN  contact: the thrust ramps down while attitude control continues, then disarm;
LANDED     thrust zero, disarm requested.

The ways back: the target lost (no vision fix for ``vision_lost_timeout_s``) in HOMING, ORBIT or
DESCENT -> REACQUIRE (climb back to the top of the sphere on GPS and wait for the target; bounded
retries, then ``on_retries_exhausted``: HOLD, a GPS-following safe hold above the platform, or
ABORT, which tells the daemon to hand over to the autopilot's ``abort_action``); authorisation
withdrawn (chi = 0, which includes a stale platform link) during DESCENT -> ORBIT unless already
below ``commit_height_m``; tracking error too large in DESCENT -> ORBIT, in ORBIT -> HOMING.
Every transition carries its time and a reason.

HOLD is not a dead end (issue 10.4): exhausted retries are a pause, not a verdict. While the total
landing-time budget ``landing_budget_s`` (counted from the supervisor's start, i.e. OFFBOARD) is
not spent, a target in steady view again (consecutive fixes, none further apart than
``vision_gap_s``, spanning ``steady_view_s``) starts a new attempt: HOLD -> HOMING with the
re-acquisition count reset. Once the budget is spent the hold stays, and it says so once (a
HOLD -> HOLD transition carrying the reason). Landing itself still waits for chi in ORBIT, so a
new attempt with chi = 0 only brings the vehicle back into the orbit.

Pure: the supervisor sees a ``SupervisorView`` of the step and returns its new state and the
transitions it took (at most one per step).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace


class Phase(enum.Enum):
    SEARCH = "search"
    HOMING = "homing"
    ORBIT = "orbit"
    DESCENT = "descent"
    TOUCHDOWN = "touchdown"
    LANDED = "landed"
    REACQUIRE = "reacquire"
    HOLD = "hold"
    ABORT = "abort"


VISION_PHASES = frozenset({Phase.HOMING, Phase.ORBIT, Phase.DESCENT})


class SafeAction(enum.Enum):
    """What to do when re-acquisition fails for good."""

    HOLD = "hold"  # the flight core keeps following the platform on GPS at the top of the sphere
    ABORT = "abort"  # phase ABORT: the daemon hands over to the autopilot (abort_action)


class AbortAction(enum.Enum):
    """The autopilot mode the daemon should command in phase ABORT."""

    HOLD = "hold"  # AUTO.LOITER
    LAND = "land"  # AUTO.LAND
    RTL = "rtl"  # AUTO.RTL


@dataclass(frozen=True, slots=True)
class Transition:
    t_s: float
    from_phase: Phase
    to_phase: Phase
    reason: str


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Thresholds of the phase logic ([companion.supervisor]); docs/PAPER-MAP.md D28 and section 4."""

    vision_frames_to_acquire: int = 5
    vision_gap_s: float = 0.2  # fixes further apart than this do not count as consecutive
    acquire_max_gps_range_m: float = 3.0
    vision_lost_timeout_s: float = 0.5
    homing_error_m: float = 0.25
    homing_rel_speed_m_s: float = 0.5
    homing_hold_s: float = 0.5
    rel_speed_tau_s: float = 0.5  # low-pass of the relative speed the convergence test reads
    descent_entry_error_m: float = 0.3
    descent_abort_error_m: float = 0.5
    rehome_error_m: float = 1.5
    feet_below_cog_m: float = 0.15  # contact when the CoG is this far (+ margin) above the deck top
    blind_hold_s: float = 1.0  # without any platform measurement this long, hover in place
    commit_height_m: float = 0.35  # CoG height above the deck below which a descent is not abandoned
    contact_margin_m: float = 0.04  # contact when the CoG is within feet_below_cog + this above the deck
    contact_hold_s: float = 0.1
    #: the contact test predicts the height this far ahead by the sink rate relative to the deck:
    #: the height it sees is one link latency old and its thrust cut takes another to arrive, so
    #: ``schedule_gains`` sets it to twice the link latency (0 on a direct link: the test as before)
    contact_lead_s: float = 0.0
    touchdown_ramp_s: float = 1.0
    touchdown_max_sink_m_s: float = 0.3  # sinking faster (not on the deck yet): the controller's thrust
    touchdown_max_deck_accel_m_s2: float = 0.3  # the deck accelerating more (and not landed yet): the same
    touchdown_start_thrust_g: float = 0.9  # the ramp starts from at most this share of the weight
    max_reacquire_retries: int = 3
    reacquire_timeout_s: float = 10.0
    on_retries_exhausted: SafeAction = SafeAction.HOLD
    abort_action: AbortAction = AbortAction.HOLD
    landing_budget_s: float = 240.0  # from OFFBOARD: no new attempt from HOLD once this is spent
    steady_view_s: float = 1.0  # consecutive fixes spanning this long start a new attempt from HOLD

    def __post_init__(self) -> None:
        if self.vision_frames_to_acquire < 1:
            raise ValueError(f"vision_frames_to_acquire must be >= 1 (got {self.vision_frames_to_acquire})")
        if self.max_reacquire_retries < 0:
            raise ValueError(f"max_reacquire_retries must be >= 0 (got {self.max_reacquire_retries})")
        positive = (
            "vision_gap_s",
            "acquire_max_gps_range_m",
            "vision_lost_timeout_s",
            "homing_error_m",
            "homing_rel_speed_m_s",
            "descent_entry_error_m",
            "descent_abort_error_m",
            "rehome_error_m",
            "touchdown_ramp_s",
            "touchdown_max_sink_m_s",
            "touchdown_max_deck_accel_m_s2",
            "touchdown_start_thrust_g",
            "reacquire_timeout_s",
            "landing_budget_s",
            "rel_speed_tau_s",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        for name in (
            "feet_below_cog_m",
            "blind_hold_s",
            "homing_hold_s",
            "commit_height_m",
            "contact_margin_m",
            "contact_hold_s",
            "contact_lead_s",
            "steady_view_s",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")
        if not self.descent_entry_error_m <= self.descent_abort_error_m:
            raise ValueError(
                f"descent_entry_error_m ({self.descent_entry_error_m}) must not exceed descent_abort_error_m "
                f"({self.descent_abort_error_m})"
            )


@dataclass(frozen=True, slots=True)
class SupervisorView:
    """What the supervisor sees of one step (errors are from the previous control step)."""

    t_s: float
    chi: bool
    landed: bool
    vision_new: bool
    gps_range_m: float | None  # |p_rel_gps|, None when the platform GPS is stale
    p_e_norm_m: float
    rel_speed_m_s: float
    height_above_deck_m: float  # CoG above the deck top, from the observer (p_hat_z)
    sink_rel_m_s: float = 0.0  # the vehicle's descent rate relative to the deck (down positive)


def predicted_height_m(cfg: SupervisorConfig, v: SupervisorView) -> float:
    """The CoG's height above the deck ``contact_lead_s`` ahead, at the sink rate relative to the deck
    (never above the measured height: a climbing vehicle is not predicted away from the deck)."""
    return v.height_above_deck_m - max(v.sink_rel_m_s, 0.0) * cfg.contact_lead_s


@dataclass(frozen=True, slots=True)
class SupervisorState:
    phase: Phase
    t_phase_s: float  # when the phase was entered
    vision_count: int  # consecutive fixes
    t_last_vision_s: float
    converged_since_s: float | None
    contact_since_s: float | None
    retries: int
    t_start_s: float = 0.0  # when the landing began (the budget's origin)
    attempt: int = 1  # 1 for the first approach, +1 for every new attempt from HOLD
    t_view_since_s: float = -math.inf  # first fix of the current run of consecutive fixes
    budget_spent_told: bool = False  # the "budget spent" decision has been announced


def supervisor_start(t_s: float, phase: Phase = Phase.SEARCH) -> SupervisorState:
    """A supervisor entering ``phase`` at t_s (a vision phase counts the target as just seen)."""
    seen = t_s if phase in VISION_PHASES else -math.inf
    return SupervisorState(phase, t_s, 0, seen, None, None, 0, t_s, 1, seen, False)


def steady_view(cfg: SupervisorConfig, st: SupervisorState, t_s: float) -> bool:
    """Enough consecutive fixes (vision_frames_to_acquire) spanning at least steady_view_s."""
    return st.vision_count >= cfg.vision_frames_to_acquire and t_s - st.t_view_since_s >= cfg.steady_view_s


def budget_left_s(cfg: SupervisorConfig, st: SupervisorState, t_s: float) -> float:
    """Seconds of the landing budget left (negative once spent)."""
    return cfg.landing_budget_s - (t_s - st.t_start_s)


def vision_lost(cfg: SupervisorConfig, st: SupervisorState, t_s: float) -> bool:
    """No fix for longer than vision_lost_timeout_s."""
    return t_s - st.t_last_vision_s > cfg.vision_lost_timeout_s


def _go(
    st: SupervisorState, t: float, to: Phase, reason: str, retries: int | None = None
) -> tuple[SupervisorState, tuple[Transition, ...]]:
    new = replace(
        st,
        phase=to,
        t_phase_s=t,
        converged_since_s=None,
        contact_since_s=None,
        retries=st.retries if retries is None else retries,
    )
    return new, (Transition(t, st.phase, to, reason),)


def _lose_target(
    cfg: SupervisorConfig, st: SupervisorState, t: float, why: str
) -> tuple[SupervisorState, tuple[Transition, ...]]:
    if st.retries >= cfg.max_reacquire_retries:
        return _exhausted(cfg, st, t, f"{why}; {st.retries} re-acquisitions used")
    return _go(
        st, t, Phase.REACQUIRE, f"{why}: climbing back to the sphere (retry {st.retries + 1})", st.retries + 1
    )


def _exhausted(
    cfg: SupervisorConfig, st: SupervisorState, t: float, why: str
) -> tuple[SupervisorState, tuple[Transition, ...]]:
    if cfg.on_retries_exhausted is SafeAction.HOLD:
        left = budget_left_s(cfg, st, t)
        if left > 0.0:
            return _go(
                st,
                t,
                Phase.HOLD,
                f"{why}: safe hold, new attempt once in steady view ({left:.0f} s budget left)",
            )
        return _go(
            replace(st, budget_spent_told=True),
            t,
            Phase.HOLD,
            f"{why}: safe hold; landing budget of {cfg.landing_budget_s:g} s spent, no new attempt",
        )
    return _go(st, t, Phase.ABORT, f"{why}: abort ({cfg.abort_action.value})")


def supervisor_step(  # noqa: C901 (complexity 29: to be split, issue 13)
    cfg: SupervisorConfig, st: SupervisorState, v: SupervisorView
) -> tuple[SupervisorState, tuple[Transition, ...]]:
    t = v.t_s
    if v.vision_new:
        if t - st.t_last_vision_s <= cfg.vision_gap_s:
            st = replace(st, vision_count=st.vision_count + 1, t_last_vision_s=t)
        else:
            st = replace(st, vision_count=1, t_last_vision_s=t, t_view_since_s=t)
    elif st.vision_count and t - st.t_last_vision_s > cfg.vision_gap_s:
        st = replace(st, vision_count=0)
    lost = vision_lost(cfg, st, t)
    acquired = st.vision_count >= cfg.vision_frames_to_acquire
    ph = st.phase

    if ph is Phase.SEARCH:
        if acquired and (v.gps_range_m is None or v.gps_range_m < cfg.acquire_max_gps_range_m):
            gps = "no GPS" if v.gps_range_m is None else f"GPS range {v.gps_range_m:.2f} m"
            return _go(st, t, Phase.HOMING, f"target in sight: {st.vision_count} consecutive fixes, {gps}")
        return st, ()

    if ph is Phase.REACQUIRE:
        if acquired:
            return _go(st, t, Phase.HOMING, f"target re-acquired: {st.vision_count} consecutive fixes")
        if t - st.t_phase_s > cfg.reacquire_timeout_s:
            return _exhausted(cfg, st, t, f"target not re-acquired within {cfg.reacquire_timeout_s:g} s")
        return st, ()

    if ph is Phase.HOMING:
        if lost:
            return _lose_target(cfg, st, t, f"target lost for {t - st.t_last_vision_s:.2f} s while homing")
        if v.p_e_norm_m < cfg.homing_error_m and v.rel_speed_m_s < cfg.homing_rel_speed_m_s:
            since = st.converged_since_s if st.converged_since_s is not None else t
            if t - since >= cfg.homing_hold_s:
                return _go(
                    st,
                    t,
                    Phase.ORBIT,
                    f"converged to the homing point: |p_e| = {v.p_e_norm_m:.3f} m, "
                    f"relative speed {v.rel_speed_m_s:.2f} m/s for {t - since:.2f} s",
                )
            return (replace(st, converged_since_s=since) if since != st.converged_since_s else st), ()
        return (replace(st, converged_since_s=None) if st.converged_since_s is not None else st), ()

    if ph is Phase.ORBIT:
        if lost:
            return _lose_target(cfg, st, t, f"target lost for {t - st.t_last_vision_s:.2f} s in orbit")
        if v.p_e_norm_m > cfg.rehome_error_m:
            return _go(
                st, t, Phase.HOMING, f"tracking error too large in orbit: |p_e| = {v.p_e_norm_m:.2f} m"
            )
        if v.chi and v.p_e_norm_m < cfg.descent_entry_error_m:
            return _go(st, t, Phase.DESCENT, f"landing authorised (chi = 1), |p_e| = {v.p_e_norm_m:.3f} m")
        return st, ()

    if ph is Phase.DESCENT:
        contact_h = cfg.feet_below_cog_m + cfg.contact_margin_m
        if v.landed:
            return _go(st, t, Phase.TOUCHDOWN, "contact: the autopilot reports ON_GROUND")
        if predicted_height_m(cfg, v) < contact_h:
            since = st.contact_since_s if st.contact_since_s is not None else t
            if t - since >= cfg.contact_hold_s:
                return _go(
                    st,
                    t,
                    Phase.TOUCHDOWN,
                    f"contact: CoG {v.height_above_deck_m:.3f} m above the deck (feet at {cfg.feet_below_cog_m:g} m)",
                )
            st = replace(st, contact_since_s=since)
        elif st.contact_since_s is not None:
            st = replace(st, contact_since_s=None)
        committed = v.height_above_deck_m < cfg.commit_height_m
        if committed:
            return st, ()
        if lost:
            return _lose_target(cfg, st, t, f"target lost for {t - st.t_last_vision_s:.2f} s during descent")
        if not v.chi:
            return _go(
                st, t, Phase.ORBIT, f"authorisation withdrawn at {v.height_above_deck_m:.2f} m above the deck"
            )
        if v.p_e_norm_m > cfg.descent_abort_error_m:
            return _go(
                st, t, Phase.ORBIT, f"tracking error too large in descent: |p_e| = {v.p_e_norm_m:.2f} m"
            )
        return st, ()

    if ph is Phase.TOUCHDOWN:
        if t - st.t_phase_s >= cfg.touchdown_ramp_s:
            return _go(st, t, Phase.LANDED, f"thrust ramped down over {cfg.touchdown_ramp_s:g} s: disarm")
        return st, ()

    if ph is Phase.HOLD:
        return _hold_step(cfg, st, t)

    return st, ()  # LANDED and ABORT are final


def _hold_step(
    cfg: SupervisorConfig, st: SupervisorState, t: float
) -> tuple[SupervisorState, tuple[Transition, ...]]:
    """HOLD: a new attempt when the target is in steady view and the budget allows (issue 10.4)."""
    left = budget_left_s(cfg, st, t)
    if left <= 0.0:
        if st.budget_spent_told:
            return st, ()
        return _go(
            replace(st, budget_spent_told=True),
            t,
            Phase.HOLD,
            f"landing budget of {cfg.landing_budget_s:g} s spent after {st.attempt} attempt(s): "
            "staying in the safe hold",
        )
    if steady_view(cfg, st, t):
        return _go(
            replace(st, attempt=st.attempt + 1),
            t,
            Phase.HOMING,
            f"attempt {st.attempt + 1}: target in steady view for {t - st.t_view_since_s:.1f} s "
            f"({st.vision_count} fixes), {left:.0f} s of the landing budget left",
            retries=0,
        )
    return st, ()
