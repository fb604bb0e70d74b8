"""Thesis-like figures of a simulation (matplotlib, Agg backend, PNG).

``write_figures(result, out_dir) -> list[Path]`` writes:

* ``trajectories.png`` — Figs. 3.9, 4.2a, 4.6a, 4.7a: left, the initial configuration with
  velocity arrows and the initial graph edges (dotted grey); right, the trajectories with the
  final configuration and final edges; obstacles (spheres as grey discs, walls as grey lines)
  and the virtual leader (black) in both. 1-D missions plot x against t (Fig. 3.6); 3-D
  missions show the x-y projection.
* ``inputs.png`` — Fig. 4.2b: ‖u_i‖ over time (solid) against each û_i (dotted, same colour);
  right panel the collision indicators σ_i (4.19) when the law has them.
* ``states.png`` — Fig. 3.9 (bottom): position and velocity components over time (leader
  dashed black).
* ``energy.png`` — the law's collective energy over time with topology switches marked.
* ``errors.png`` (missions with a leader) — Figs. 3.4/3.5: ‖p_i − δ_i − p_0‖ and
  ‖v_i − v_0‖ per agent.

Large fleets: time series show at most 200 agents (evenly chosen); all agents appear in the
configuration panels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleetctl.laws.obstacles import parse_obstacles

__all__ = ["write_figures"]

_MAX_SERIES = 200


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    """Lay out, write (110 dpi) and close ``fig``; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def _colors(n: int):
    plt = _plt()
    cmap = plt.get_cmap("tab10" if n <= 10 else "viridis")
    if n <= 10:
        return [cmap(i) for i in range(n)]
    return [cmap(x) for x in np.linspace(0, 0.95, n)]


def _series_agents(n: int) -> np.ndarray:
    if n <= _MAX_SERIES:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, _MAX_SERIES).round().astype(int))


def _draw_obstacles(ax, mission):
    from matplotlib.patches import Circle

    obstacles = parse_obstacles(mission.model.obstacles)
    for sph in obstacles.spheres:
        c = sph.center
        ax.add_patch(Circle((c[0], c[1] if len(c) > 1 else 0.0), sph.radius, color="0.35", alpha=0.8, zorder=1))
    for wall in obstacles.walls:
        y, a = wall.point, wall.normal
        if len(a) >= 2:
            tvec = np.array([-a[1], a[0]])
            pts = np.array([y[:2] - 1e3 * tvec, y[:2] + 1e3 * tvec])
            ax.plot(pts[:, 0], pts[:, 1], color="0.35", lw=3, zorder=1)


def _draw_edges(ax, p2, edges):
    from matplotlib.collections import LineCollection

    if edges.shape[1] == 0:
        return
    src, dst = edges
    keep = src < dst if _symmetric(edges) else np.ones_like(src, bool)
    segs = np.stack([p2[src[keep]], p2[dst[keep]]], axis=1)
    ax.add_collection(LineCollection(segs, colors="0.55", linestyles=":", linewidths=0.9, zorder=2))
    if not keep.all() or not _symmetric(edges):  # digraph: one-way edges get an arrow src -> dst
        pairs = set(zip(src.tolist(), dst.tolist()))
        one = np.array([(b, a) not in pairs for a, b in zip(src.tolist(), dst.tolist())], bool)
        if one.any() and one.sum() <= 5000:
            a, d = p2[src[one]], p2[dst[one]] - p2[src[one]]
            ax.quiver(a[:, 0], a[:, 1], 0.8 * d[:, 0], 0.8 * d[:, 1], color="0.45", angles="xy",
                      scale_units="xy", scale=1, width=0.0025, headwidth=5, headlength=6, zorder=2)


def _symmetric(edges) -> bool:
    s = set(zip(edges[0].tolist(), edges[1].tolist()))
    return all((b, a) in s for a, b in s)


def _config(ax, p2, v2, edges, colors, mission, title, leader=None):
    _draw_obstacles(ax, mission)
    _draw_edges(ax, p2, edges)
    ax.scatter(p2[:, 0], p2[:, 1], c=colors, s=28 if len(p2) <= 100 else 6, zorder=3)
    sp = np.linalg.norm(v2, axis=1)
    if len(p2) <= 200 and np.any(sp > 0):
        span = max(np.ptp(p2[:, 0]), np.ptp(p2[:, 1]), 1e-9)
        w = v2 / np.where(sp > 0, sp, 1)[:, None] * 0.08 * span
        ax.quiver(p2[:, 0], p2[:, 1], w[:, 0], w[:, 1], color=colors, angles="xy",
                  scale_units="xy", scale=1, width=0.004, zorder=4)
    if leader is not None:
        ax.plot(leader[0], leader[1], marker="*", color="k", ms=12, zorder=5, ls="none", label="leader")
    ax.set_title(title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.margins(0.08)  # keep the velocity arrows of the outermost agents inside the axes
    ax.autoscale_view()


def _traj_2d(result, out: Path, colors) -> Path:
    plt = _plt()
    m = result.mission
    p, v = result.p, result.v
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 5.5))
    lp = result.leader_p
    _config(a0, p[0][:, :2], v[0][:, :2], result.edges_initial, colors, m,
            "initial configuration and graph", None if lp is None else lp[0, :2])
    for i in _series_agents(p.shape[1]):
        a1.plot(p[:, i, 0], p[:, i, 1], color=colors[i], lw=0.8, ls="--", alpha=0.8)
    if lp is not None:
        a1.plot(lp[:, 0], lp[:, 1], color="k", lw=1.2)
    _config(a1, p[-1][:, :2], v[-1][:, :2], result.edges_final, colors, m,
            f"trajectories and final configuration (t = {result.t[-1]:g} s)",
            None if lp is None else lp[-1, :2])
    if p.shape[2] == 3:
        fig.suptitle("x-y projection of a 3-D mission")
    return _save(fig, out / "trajectories.png")


def _traj_1d(result, out: Path, colors) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i in _series_agents(result.p.shape[1]):
        ax.plot(result.t, result.p[:, i, 0], color=colors[i], lw=1, label=f"{i + 1}" if result.p.shape[1] <= 15 else None)
    if result.leader_p is not None:
        ax.plot(result.t, result.leader_p[:, 0], color="k", ls="--", lw=1.2, label="leader")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("p [m]")
    ax.set_title("positions (1-D mission)")
    if result.p.shape[1] <= 15:
        ax.legend(fontsize=7, ncol=2)
    return _save(fig, out / "trajectories.png")


def _inputs(result, out: Path, colors) -> Path:
    plt = _plt()
    has_sigma = result.sigma is not None and np.isfinite(result.sigma).any()
    fig, axes = plt.subplots(1, 2 if has_sigma else 1, figsize=(12 if has_sigma else 7, 4.5), squeeze=False)
    ax = axes[0, 0]
    un = np.linalg.norm(result.u, axis=2)
    ub = result.mission.input_bound
    for i in _series_agents(un.shape[1]):
        ax.plot(result.t, un[:, i], color=colors[i], lw=1)
        if ub is not None:
            ax.axhline(ub[i], color=colors[i], ls=":", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖u_i‖")
    ax.set_title("input norms" + (" (dotted: bounds û_i)" if ub is not None else ""))
    if has_sigma:
        ax2 = axes[0, 1]
        for i in _series_agents(un.shape[1]):
            ax2.plot(result.t, result.sigma[:, i], color=colors[i], lw=1)
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("σ_i")
        ax2.set_title("collision indicators σ_i (4.19)")
        ax2.set_ylim(bottom=0)
    return _save(fig, out / "inputs.png")


def _states(result, out: Path, colors) -> Path:
    plt = _plt()
    n = result.p.shape[2]
    fig, axes = plt.subplots(2, n, figsize=(4.5 * n, 6), squeeze=False, sharex=True)
    names = "xyz"
    for d in range(n):
        for row, (arr, lead, unit) in enumerate(((result.p, result.leader_p, "m"), (result.v, result.leader_v, "m/s"))):
            ax = axes[row, d]
            for i in _series_agents(arr.shape[1]):
                ax.plot(result.t, arr[:, i, d], color=colors[i], lw=0.9)
            if lead is not None:
                ax.plot(result.t, lead[:, d], color="k", ls="--", lw=1.2)
            ax.set_ylabel(f"{'p' if row == 0 else 'v'}_{names[d]} [{unit}]")
            if row == 1:
                ax.set_xlabel("t [s]")
    axes[0, 0].set_title("positions")
    axes[1, 0].set_title("velocities")
    return _save(fig, out / "states.png")


def _energy(result, out: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(result.t, result.energy, color="C0", lw=1.2)
    for ts in result.switch_times[:500]:
        ax.axvline(ts, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("collective energy")
    ax.set_title(f"collective energy ({len(result.switch_times)} topology switches, grey)")
    return _save(fig, out / "energy.png")


def _errors(result, out: Path, colors) -> Path:
    plt = _plt()
    m = result.mission
    N, n = result.p.shape[1:]
    offs = np.zeros((N, n)) if m.model.offsets is None else np.asarray(m.model.offsets, float)
    ep = np.linalg.norm(result.p - offs[None] - result.leader_p[:, None, :], axis=2)
    ev = np.linalg.norm(result.v - result.leader_v[:, None, :], axis=2)
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i in _series_agents(N):
        a0.plot(result.t, ep[:, i], color=colors[i], lw=1)
        a1.plot(result.t, ev[:, i], color=colors[i], lw=1)
    a0.set_title("position error ‖p_i − δ_i − p_0‖")
    a1.set_title("velocity error ‖v_i − v_0‖")
    for a, u in ((a0, "m"), (a1, "m/s")):
        a.set_xlabel("t [s]")
        a.set_ylabel(f"[{u}]")
    return _save(fig, out / "errors.png")


def write_figures(result, out_dir) -> list[Path]:
    """Write the figures of ``result`` (a :class:`fleetctl.sim.SimResult`) into ``out_dir``."""
    out = Path(out_dir)
    colors = _colors(result.p.shape[1])
    paths = [(_traj_1d if result.p.shape[2] == 1 else _traj_2d)(result, out, colors),
             _inputs(result, out, colors), _states(result, out, colors), _energy(result, out)]
    if result.leader_p is not None:
        paths.append(_errors(result, out, colors))
    return paths
