"""Figures of a flown mission that ``fleetctl sim`` has no counterpart for (matplotlib, Agg, PNG).

* ``separation.png`` — over time: the minimum pair distance in the mission's plane/space
  against ``flight.min_separation`` (and the minimum 3-D separation of the whole flight), λ2
  of the proximity graph with the disconnected ticks marked, the velocity spread.
* ``ideal.png`` — flown against ``fleetctl sim`` from the same initial state: paths (flown
  solid, ideal dashed; 1-D missions: x over t) and the distance ‖p_i − p_i,ideal‖ per agent
  over time.

The other figures of a flight are :mod:`fleetctl.plots`' own (trajectories with the graph,
input norms against the bounds, leader errors), drawn from the flown series.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleetctl.plots import _colors, _plt, _series_agents


def _write(fig, path: Path, **adjust) -> Path:
    """Fixed margins (no tight_layout: it lays the text out twice, the slow part), 100 dpi."""
    fig.subplots_adjust(**adjust)
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return path


def separation_figure(out: Path, t, min_sep, lambda2, connected, vel_spread, *, min_separation: float,
                      min_physical: float | None = None, radius=None) -> Path:
    """``separation.png`` from per-tick series (K,) [s, m, -, bool, m/s]."""
    plt = _plt()
    t = np.asarray(t, float)
    fig, axs = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax = axs[0]
    ax.plot(t, min_sep, lw=1.2, color="C0", label="min ‖p_i − p_j‖ (mission plane/space)")
    ax.axhline(min_separation, color="C3", ls="--", lw=1, label=f"flight.min_separation = {min_separation:g} m")
    ax.set_ylabel("[m]")
    ttl = "minimum separation"
    if min_physical is not None and np.isfinite(min_physical):
        ttl += f" (3-D over the flight: {min_physical:.2f} m)"
    ax.set_title(ttl)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, loc="lower right")
    ax = axs[1]
    lam = np.asarray(lambda2, float)
    if np.isfinite(lam).any():
        ax.plot(t, lam, lw=1.2, color="C2", label="λ2")
        bad = ~np.asarray(connected, bool) & np.isfinite(lam)
        if bad.any():
            ax.plot(t[bad], np.zeros(bad.sum()), "r|", ms=9, label="disconnected")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_ylabel("λ2")
    r = "" if radius is None else (f" (r = {float(radius):g} m)" if np.ndim(radius) == 0 else " (r_i)")
    ax.set_title("algebraic connectivity of the proximity graph" + r)
    ax = axs[2]
    ax.plot(t, vel_spread, lw=1.2, color="C1")
    ax.set_ylabel("[m/s]")
    ax.set_title("velocity spread max ‖v_i − v_j‖")
    ax.set_xlabel("t [s]")
    return _write(fig, Path(out) / "separation.png", left=0.1, right=0.97, bottom=0.07, top=0.95, hspace=0.3)


def ideal_figure(out: Path, t, p, ideal_t, ideal_p, *, stats: dict | None = None) -> Path:
    """``ideal.png``: flown positions ``p`` (T, N, n) at ``t`` (T,) against the ideal run
    ``ideal_p`` (T', N, n) at ``ideal_t`` (T',) (matched at the nearest earlier sample)."""
    plt = _plt()
    t, p = np.asarray(t, float), np.asarray(p, float)
    it, ip = np.asarray(ideal_t, float), np.asarray(ideal_p, float)
    N, n = p.shape[1], p.shape[2]
    colors = _colors(N)
    j = np.clip(np.searchsorted(it, t), 0, len(it) - 1)
    q = ip[j]
    dist = np.linalg.norm(p - q, axis=2)
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(13, 5.2))
    for i in _series_agents(N):
        if n == 1:
            a0.plot(t, p[:, i, 0], color=colors[i], lw=1.1)
            a0.plot(it, ip[:, i, 0], color=colors[i], lw=1.0, ls="--")
        else:
            a0.plot(p[:, i, 0], p[:, i, 1], color=colors[i], lw=1.1)
            a0.plot(ip[:, i, 0], ip[:, i, 1], color=colors[i], lw=1.0, ls="--")
            a0.plot(p[-1, i, 0], p[-1, i, 1], "o", color=colors[i], ms=4)
        a1.plot(t, dist[:, i], color=colors[i], lw=1)
    if n == 1:
        a0.set_xlabel("t [s]")
        a0.set_ylabel("x [m]")
    else:
        a0.set_xlabel("x [m]")
        a0.set_ylabel("y [m]")
        a0.set_aspect("equal", adjustable="datalim")
    a0.set_title("flown (solid) vs ideal model (dashed)" + (", x-y projection" if n == 3 else ""))
    a1.set_xlabel("t [s]")
    a1.set_ylabel("‖p_i − p_i,ideal‖ [m]")
    s = stats or {}
    if s.get("distance_rms_m") is not None:
        a1.set_title(f"distance to the ideal run (RMS {s['distance_rms_m']:.2f} m, max {s['distance_max_m']:.2f} m)")
    else:
        a1.set_title("distance to the ideal run")
    a1.set_ylim(bottom=0)
    return _write(fig, Path(out) / "ideal.png", left=0.06, right=0.98, bottom=0.1, top=0.93, wspace=0.2)
