"""Figures of a run in the manner of the paper's Figs. 4-9, from the run folder's logs.

Truth (``truth.csv``) gives the paths, speeds and actual rates; the companion's
``controller.csv`` gives the controller's own signals (th_p, Rb3e, mu_e, the adaptive
estimates, thrust and rate commands). Phase changes and chi are marked on every time plot.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from missions.score import read_events, read_table

# Theta of docs/PAPER-MAP.md D4: the consistent weights of the basis (sin 0.2t, cos 0.2t, 1).
THETA_T4 = (0.0, -0.4, 0.0, 0.0, 0.4, 0.0, 0.5, 0.0, 0.0)


def _vec(tab: dict[str, np.ndarray], stem: str, n: int = 3) -> np.ndarray:
    return np.stack([tab[f"{stem}_{i}"] for i in range(n)], axis=1)


def _marks(ax, marks: list[tuple[float, str]]) -> None:
    for t, label in marks:
        ax.axvline(t, color="0.6", lw=0.8, ls="--")
        ax.text(
            t, 1.0, label, transform=ax.get_xaxis_transform(), fontsize=7, rotation=90, va="top", ha="right"
        )


def _phase_marks(ctrl: dict[str, np.ndarray], events: list[dict]) -> list[tuple[float, str]]:
    marks: list[tuple[float, str]] = []
    if ctrl and "phase" in ctrl:
        ph = ctrl["phase"]
        for i in range(1, len(ph)):
            if ph[i] != ph[i - 1]:
                marks.append((float(ctrl["t_s"][i]), str(ph[i])))
    for e in events:
        if e.get("kind") in ("TOUCHDOWN", "CRASH"):
            marks.append((float(e["t_s"]), f"{e['kind'].lower()} (truth)"))
    return marks


def draw_figures(run_dir: Path) -> list[Path]:
    """Draw every figure the logs allow; return their paths."""
    run_dir = Path(run_dir)
    truth = read_table(run_dir / "truth.csv")
    ctrl_path = run_dir / "controller.csv"
    ctrl = read_table(ctrl_path) if ctrl_path.exists() else {}
    events = read_events(run_dir / "events.jsonl")
    if not truth or len(truth.get("t_s", ())) < 2:
        return []
    marks = _phase_marks(ctrl, events)
    out = [_fig4(run_dir, truth, events), _fig6(run_dir, truth, marks)]
    if ctrl and len(ctrl.get("t_s", ())) > 2:
        out += [
            _fig5(run_dir, truth, ctrl, marks),
            _fig7(run_dir, ctrl, marks),
            _fig8(run_dir, truth, ctrl, marks),
            _fig9(run_dir, ctrl, marks),
        ]
    return out


def _finish(fig, axs, marks: list[tuple[float, str]], title: str, path: Path) -> Path:
    """Phase marks and a grid on every time axis, the title on the first, then save."""
    for ax in axs:
        _marks(ax, marks)
        ax.grid(alpha=0.3)
    axs[0].set_title(title)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fig4(run_dir: Path, truth, events) -> Path:
    """Fig. 4: the 3-D path of the quadrotor against the platform's reference point."""
    fig = plt.figure(figsize=(7.5, 6))
    ax = fig.add_subplot(projection="3d")
    q = np.stack([truth["p_n_m"], truth["p_e_m"], -truth["p_d_m"]], axis=1)
    r = np.stack([truth["plat_p_n_m"], truth["plat_p_e_m"], -truth["plat_p_d_m"]], axis=1)
    ax.plot(q[:, 0], q[:, 1], q[:, 2], lw=1.2, label="quadrotor CoG")
    ax.plot(r[:, 0], r[:, 1], r[:, 2], lw=1.2, label="platform (deck top centre)")
    ax.scatter(*q[0], marker="o", color="C0", s=15)
    for e in events:
        if e.get("kind") in ("TOUCHDOWN", "CRASH"):
            i = int(np.searchsorted(truth["t_s"], e["t_s"]))
            i = min(i, len(truth["t_s"]) - 1)
            ax.scatter(*q[i], marker="x", color="C3", s=40, label=e["kind"].lower())
    ax.set_xlabel("north (m)")
    ax.set_ylabel("east (m)")
    ax.set_zlabel("up (m, deck top at 0)")
    ax.set_title("Fig. 4: 3-D paths")
    ax.legend(fontsize=8)
    return _save(fig, run_dir / "fig4_path.png")


def _fig5(run_dir: Path, truth, ctrl, marks) -> Path:
    """Fig. 5: th_p, Rb3e, mu_e and the rate-tracking error omega_e."""
    t = ctrl["t_s"]
    fig, axs = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    axs[0].plot(t, _vec(ctrl, "th_p_m_s"))
    axs[0].set_ylabel("th_p (m/s)")
    axs[0].legend(["n", "e", "d"], fontsize=7, ncol=3)
    axs[1].plot(t, _vec(ctrl, "rb3e", 2))
    axs[1].set_ylabel("Rb3e (-)")
    axs[2].plot(t, _vec(ctrl, "mu_e_ned_m_s"))
    axs[2].set_ylabel("mu_e (m/s)")
    rates = np.stack(
        [np.interp(t, truth["t_s"], truth[c]) for c in ("p_rad_s", "q_rad_s", "r_rad_s")], axis=1
    )
    cmd = np.stack([ctrl["p_cmd"], ctrl["q_cmd"], ctrl["r_cmd"]], axis=1)
    axs[3].plot(t, rates - cmd)
    axs[3].set_ylabel("omega_e (rad/s)")
    axs[3].legend(["p", "q", "r"], fontsize=7, ncol=3)
    axs[3].set_xlabel("t (s)")
    return _finish(fig, axs, marks, "Fig. 5: tracking errors", run_dir / "fig5_errors.png")


def _fig6(run_dir: Path, truth, marks) -> Path:
    """Fig. 6: the quadrotor's speed against the platform's."""
    t = truth["t_s"]
    vq = np.stack([truth["v_n_m_s"], truth["v_e_m_s"], truth["v_d_m_s"]], axis=1)
    vr = np.stack([truth["plat_v_n_m_s"], truth["plat_v_e_m_s"], truth["plat_v_d_m_s"]], axis=1)
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axs[0].plot(t, np.linalg.norm(vq, axis=1), label="|v| quadrotor")
    axs[0].plot(t, np.linalg.norm(vr, axis=1), label="|v| platform")
    axs[0].set_ylabel("speed (m/s)")
    axs[0].legend(fontsize=8)
    for i, (a, c) in enumerate(zip("ned", ("C0", "C1", "C2"))):
        axs[1].plot(t, vq[:, i], color=c, label=f"v_{a} quadrotor")
        axs[1].plot(t, vr[:, i], color=c, ls="--", label=f"v_{a} platform")
    axs[1].set_ylabel("velocity NED (m/s)")
    axs[1].set_xlabel("t (s)")
    axs[1].legend(fontsize=7, ncol=3)
    return _finish(fig, axs, marks, "Fig. 6: speeds", run_dir / "fig6_speeds.png")


def _fig7(run_dir: Path, ctrl, marks) -> Path:
    """Fig. 7: the robust gain rho_hat and the nine basis weights Theta_hat (D4 references dashed)."""
    t = ctrl["t_s"]
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axs[0].plot(t, ctrl["rho_hat_m_s"])
    axs[0].set_ylabel("rho_hat (m/s)")
    th = _vec(ctrl, "theta_hat_m_s", 9)
    for i in range(9):
        axs[1].plot(t, th[:, i], color=f"C{i}", lw=1.0, label=f"Theta_{i + 1}")
        axs[1].axhline(THETA_T4[i], color=f"C{i}", lw=0.6, ls=":")
    axs[1].set_ylabel("Theta_hat (m/s)")
    axs[1].set_xlabel("t (s)")
    axs[1].legend(fontsize=6, ncol=5)
    return _finish(fig, axs, marks, "Fig. 7: adaptive estimates", run_dir / "fig7_adaptive.png")


def _fig8(run_dir: Path, truth, ctrl, marks) -> Path:
    """Fig. 8: the thrust T and the body-rate commands (the autopilot's rate loop makes the torques)."""
    t = ctrl["t_s"]
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axs[0].plot(t, ctrl["thrust_n"], label="T commanded")
    axs[0].plot(truth["t_s"], truth["thrust_n"], lw=0.8, label="T rotors (truth)")
    axs[0].set_ylabel("thrust (N)")
    axs[0].legend(fontsize=8)
    axs[1].plot(t, np.stack([ctrl["p_cmd"], ctrl["q_cmd"], ctrl["r_cmd"]], axis=1))
    axs[1].set_ylabel("rate setpoint (rad/s)")
    axs[1].legend(["p", "q", "r"], fontsize=7, ncol=3)
    axs[1].set_xlabel("t (s)")
    return _finish(fig, axs, marks, "Fig. 8: thrust and rate commands", run_dir / "fig8_thrust_rates.png")


def _fig9(run_dir: Path, ctrl, marks) -> Path:
    """Fig. 9: position errors p_e and attitude errors (Rb3e, psi_e) over the flight."""
    t = ctrl["t_s"]
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axs[0].plot(t, _vec(ctrl, "p_e_ned_m"))
    axs[0].set_ylabel("p_e = p_Q - p_t (m)")
    axs[0].legend(["n", "e", "d"], fontsize=7, ncol=3)
    axs[1].plot(t, _vec(ctrl, "rb3e", 2))
    axs[1].plot(t, ctrl["psi_e_rad"])
    axs[1].set_ylabel("angle errors")
    axs[1].legend(["Rb3e_1", "Rb3e_2", "psi_e (rad)"], fontsize=7, ncol=3)
    axs[2].plot(t, ctrl["thrust_n"])
    axs[2].set_ylabel("T (N)")
    axs[2].set_xlabel("t (s)")
    return _finish(
        fig, axs, marks, "Fig. 9: position and angle errors, thrust", run_dir / "fig9_errors_thrust.png"
    )
