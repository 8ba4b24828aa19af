"""First-order-plus-dead-time fits, as docs/PX4-INNER-LOOP.md (and the recordings' notes) define them.

Rate doublets: unity gain, ``tau dy/dt = u(t - d) - y`` with the exact command trace u (piecewise
constant, given as its edges) and the pre-step rate ``y0`` as the initial state, least squares over
[edge - 50 ms, end of the zero phase + 0.5 s] on the grid delay 0..150 ms (1 ms) x tau 5..600 ms
(2 ms).  The response is written in closed form (superposed delayed step responses), so the fit
is exact on the sample times, whatever their spacing.

Thrust steps: ``a_up - a_up0 = K x + c (vz - vz0)``, ``tau dx/dt = u(t - d) - x``, u the thrust
command minus its hover value; K and c by linear least squares for each (d, tau) on the grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DELAYS_S = np.arange(0.0, 0.1505, 0.001)
TAUS_S = np.arange(0.005, 0.6005, 0.002)


@dataclass(frozen=True)
class Fit:
    delay_s: float
    tau_s: float
    rms: float
    gain: float = 1.0
    drag_per_s: float = 0.0


def _steps(t: np.ndarray, edges: list[tuple[float, float]], delay: float, tau: float) -> np.ndarray:
    """Sum of delayed first-order step responses: sum_j du_j (1 - exp(-(t - t_j - d)/tau)) H(.)."""
    out = np.zeros_like(t)
    for t_j, du in edges:
        s = t - t_j - delay
        out += np.where(s > 0.0, du * (1.0 - np.exp(-np.maximum(s, 0.0) / tau)), 0.0)
    return out


def fit_rate_step(
    t: np.ndarray, y: np.ndarray, edges: list[tuple[float, float]], y0: float, t_start: float, t_end: float
) -> Fit:
    """Unity-gain FOPDT of ``y(t)`` to the command with ``edges`` [(t, du)], window [t_start, t_end]."""
    keep = (t >= t_start) & (t <= t_end)
    tt, yy = t[keep], y[keep]
    best = Fit(np.nan, np.nan, np.inf)
    for tau in TAUS_S:
        free = y0 * np.exp(-(tt - t_start) / tau)
        # all delays at once: rows = delays
        s = tt[None, :] - DELAYS_S[:, None]
        model = np.repeat(free[None, :], len(DELAYS_S), axis=0)
        for t_j, du in edges:
            a = s - t_j
            model += np.where(a > 0.0, du * (1.0 - np.exp(-np.maximum(a, 0.0) / tau)), 0.0)
        rms = np.sqrt(np.mean((model - yy[None, :]) ** 2, axis=1))
        i = int(np.argmin(rms))
        if rms[i] < best.rms:
            best = Fit(float(DELAYS_S[i]), float(tau), float(rms[i]))
    return best


def fit_thrust_steps(
    t: np.ndarray,
    a_up: np.ndarray,
    vz: np.ndarray,
    edges: list[tuple[float, float]],
    t_start: float,
    t_end: float,
) -> Fit:
    """FOPDT from thrust command to vertical specific force with a drag term (K, c free)."""
    keep = (t >= t_start) & (t <= t_end)
    tt, aa, vv = t[keep], a_up[keep], vz[keep]
    before = tt < edges[0][0]
    da = aa - aa[before].mean()
    dv = vv - vv[before].mean()
    best = Fit(np.nan, np.nan, np.inf)
    delays = DELAYS_S[DELAYS_S <= 0.05 + 1e-9]  # a thrust path delay beyond 50 ms is not in question
    vv = float(dv @ dv)
    va = float(dv @ da)
    for tau in TAUS_S:
        s = tt[None, :] - delays[:, None]
        x = np.zeros_like(s)
        for t_j, du in edges:
            a = s - t_j
            x += np.where(a > 0.0, du * (1.0 - np.exp(-np.maximum(a, 0.0) / tau)), 0.0)
        xx = np.einsum("ij,ij->i", x, x)
        xv = x @ dv
        xa = x @ da
        det = xx * vv - xv * xv
        k = (xa * vv - xv * va) / det
        c = (xx * va - xv * xa) / det
        res = da[None, :] - k[:, None] * x - c[:, None] * dv[None, :]
        rms = np.sqrt(np.mean(res**2, axis=1))
        i = int(np.argmin(rms))
        if rms[i] < best.rms:
            best = Fit(float(delays[i]), float(tau), float(rms[i]), float(k[i]), float(c[i]))
    return best
