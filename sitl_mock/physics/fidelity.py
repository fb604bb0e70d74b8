"""Replay the PX4 SIH recordings' manoeuvres on the mock and compare trajectories.

``../shared/data/px4_sih/*.csv`` hold LOCAL_POSITION_NED recorded from real PX4 SITL (SIH
quadrotor, default parameters) flying the manoeuvres in :data:`MANOEUVRES` (see the README
there). :func:`fly` flies the same procedure directly through :class:`QuadBank` (no MAVLink):
arm, takeoff to 2.5 m (position setpoint, climb at MPC_TKO_SPEED 1.5 m/s), hold until above 2 m
with |vz| < 0.1 m/s and >= 8 s after takeoff, 2 s more hold, 2 s of zero-velocity offboard
setpoints, then the segments, each setpoint re-sent at 20 Hz (zero-order hold between).

:func:`compare` returns the RMS of the 3-D position difference over the recording's samples,
both positions taken relative to their value at the recording's first sample time, as the
recording is.

The recordings also contain a slow horizontal drift that does not depend on the manoeuvre
(same profile in every file, time-locked to the procedure; see ``docs/mock_fidelity.md``).
:func:`common_drift` estimates it from the cross-axis residuals of *other* recordings, so
``compare(..., drift_from=others)`` is a held-out prediction, never the file's own data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .params import QuadParams
from .quad import QuadBank
from .setpoints import Setpoints

__all__ = ["MANOEUVRES", "Recording", "load_recording", "fly", "compare", "common_drift",
           "default_data_dir", "fidelity_report", "fly_many", "models_on_recordings"]

# (duration s, kind, NED vector); kind "vel" = type_mask 3527, "acc" = type_mask 3135
MANOEUVRES: dict[str, list[tuple[float, str, tuple[float, float, float]]]] = {
    "vel_step_2": [(6.0, "vel", (2.0, 0.0, 0.0)), (6.0, "vel", (0.0, 0.0, 0.0))],
    "vel_step_5": [(6.0, "vel", (0.0, 5.0, 0.0)), (6.0, "vel", (0.0, 0.0, 0.0))],
    "vel_climb": [(4.0, "vel", (0.0, 0.0, -2.0)), (4.0, "vel", (0.0, 0.0, 1.0)),
                  (4.0, "vel", (0.0, 0.0, 0.0))],
    "acc_pulse": [(3.0, "acc", (1.5, 0.0, 0.0)), (3.0, "acc", (-1.5, 0.0, 0.0)),
                  (6.0, "vel", (0.0, 0.0, 0.0))],
}

TAKEOFF_ALT_M = 2.5      # MIS_TAKEOFF_ALT
TAKEOFF_SPEED_M_S = 1.5  # MPC_TKO_SPEED


@dataclass
class Recording:
    """One recording: ``t`` (T,) s from the first segment's start, ``pos`` (T, 3) NED m
    relative to the first sample."""

    name: str
    t: np.ndarray
    pos: np.ndarray


def default_data_dir() -> Path:
    """``../shared/data/px4_sih`` relative to the repository root (CI has ../shared beside it)."""
    return Path(__file__).resolve().parents[2].parent / "shared" / "data" / "px4_sih"


def load_recording(path) -> Recording:
    """Read ``t, x, y, z`` rows (a header line is allowed); raises ValueError naming the file."""
    path = Path(path)
    try:
        data = np.loadtxt(path, delimiter=",", ndmin=2, comments="#",
                          skiprows=_header_lines(path))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read recording: {exc}") from exc
    if data.shape[1] != 4 or data.shape[0] < 2:
        raise ValueError(f"{path}: expected rows 't,x,y,z', got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{path}: non-finite values")
    return Recording(path.stem, data[:, 0].copy(), data[:, 1:].copy())


def _header_lines(path: Path) -> int:
    with open(path) as f:
        first = f.readline()
    try:
        [float(x) for x in first.split(",")]
        return 0
    except ValueError:
        return 1


def fly(name: str, params: QuadParams | None = None, physics_hz: float = 250.0,
        setpoint_hz: float = 20.0):
    """Fly manoeuvre ``name`` on one mock quadrotor; return (t (T,), pos (T, 3) NED).

    t = 0 at the start of the first segment; one sample per physics step until the end.
    """
    t, p = fly_many([name], params, physics_hz, setpoint_hz)
    return t, p[:, 0, :]


def fly_many(names: list[str], params: QuadParams | None = None, physics_hz: float = 250.0,
             setpoint_hz: float = 20.0):
    """Fly several manoeuvres at once, one vehicle each (a bank of len(names) vehicles).

    ``params`` fields may be (len(names),) arrays. Returns (t (T,), pos (T, V, 3) NED m), with
    t = 0 at the start of the first segment. All manoeuvres must have the same total duration.
    """
    segs = [MANOEUVRES[nm] for nm in names]
    totals = {round(sum(s[0] for s in sg), 9) for sg in segs}
    if len(totals) != 1:
        raise ValueError("fly_many: manoeuvres must have equal total durations")
    total = totals.pop()
    nv = len(names)
    dt = 1.0 / physics_hz
    per_sp = max(1, int(round(physics_hz / setpoint_hz)))
    bank = QuadBank(nv, params if params is not None else QuadParams(), np.zeros((nv, 3)))
    sp = Setpoints.empty(nv)
    bank.armed[:] = True
    for _ in range(int(physics_hz)):          # 1 s armed on the ground
        bank.step(dt, sp)
    # takeoff: position setpoint climbing at the takeoff speed with velocity feed-forward
    t_to = 0.0
    z_sp = 0.0
    while True:
        z_sp = max(-TAKEOFF_ALT_M, z_sp - TAKEOFF_SPEED_M_S * dt)
        climbing = z_sp > -TAKEOFF_ALT_M
        sp.pos[:] = (0.0, 0.0, z_sp)
        sp.vel[:] = (0.0, 0.0, -TAKEOFF_SPEED_M_S if climbing else 0.0)
        bank.step(dt, sp)
        t_to += dt
        done = (t_to >= 8.0 and np.all(-bank.pos_ned[:, 2] > 2.0)
                and np.all(np.abs(bank.vel_ned[:, 2]) < 0.1))
        if done or t_to > 30.0:
            break
    sp.vel[:] = np.nan                        # 2 s more in Hold at the takeoff point
    for _ in range(int(2 * physics_hz)):
        bank.step(dt, sp)
    sp.pos[:] = np.nan                        # offboard, zero velocity, 2 s
    sp.vel[:] = 0.0
    for _ in range(int(2 * physics_hz)):
        bank.step(dt, sp)
    n_steps = int(round(total * physics_hz))
    ts = np.arange(n_steps + 1) * dt
    out = np.empty((n_steps + 1, nv, 3))
    out[0] = bank.pos_ned
    bounds = [np.cumsum([s[0] for s in sg]) for sg in segs]
    for k in range(n_steps):
        if k % per_sp == 0:                   # a new setpoint message arrives
            t = k * dt
            for v in range(nv):
                j = min(int(np.searchsorted(bounds[v], t + 1e-9, side="right")), len(segs[v]) - 1)
                _, kind, vec = segs[v][j]
                sp.vel[v] = vec if kind == "vel" else np.nan
                sp.acc[v] = vec if kind == "acc" else np.nan
        bank.step(dt, sp)
        out[k + 1] = bank.pos_ned
    return ts, out


def _resample(t_model, p_model, t):
    return np.stack([np.interp(t, t_model, p_model[:, k]) for k in range(3)], axis=1)


def model_on_recording(rec: Recording, params: QuadParams | None = None) -> np.ndarray:
    """Model positions at the recording's times, relative to the first sample (T, 3)."""
    return models_on_recordings([rec], params)[0]


def models_on_recordings(recs: list[Recording], params: QuadParams | None = None):
    """Like :func:`model_on_recording` for several recordings, flown as one bank."""
    tm, pm = fly_many([r.name for r in recs], params)
    out = []
    for v, rec in enumerate(recs):
        p = _resample(tm, pm[:, v, :], rec.t)
        out.append(p - p[0])
    return out


# Which axes of each recording are "cross" axes (not commanded, so their motion is drift).
_CROSS_AXES = {"vel_step_2": (1,), "acc_pulse": (1,), "vel_climb": (0, 1), "vel_step_5": (0,)}


def common_drift(recs: list[Recording], params: QuadParams | None = None,
                 grid: np.ndarray | None = None, smooth_s: float = 0.5):
    """Estimate the manoeuvre-independent horizontal drift from the recordings ``recs``.

    For every recording, the residual (recorded - model) on its uncommanded horizontal axes
    is taken as a sample of the drift on that axis; samples are averaged per axis over the
    recordings that have it, on ``grid`` (default 0..12 s at 100 Hz), and smoothed with a
    moving average of ``smooth_s``. Returns (grid (G,), drift (G, 3)) NED m; axes no
    recording informs stay 0; down is 0.
    """
    if grid is None:
        grid = np.arange(0.0, 12.0 + 1e-9, 0.01)
    acc = np.zeros((grid.size, 3))
    cnt = np.zeros(3)
    for rec, model in zip(recs, models_on_recordings(list(recs), params)):
        res = rec.pos - model
        for ax in _CROSS_AXES.get(rec.name, ()):
            acc[:, ax] += np.interp(grid, rec.t, res[:, ax])
            cnt[ax] += 1
    drift = np.where(cnt > 0, acc / np.maximum(cnt, 1), 0.0)
    w = max(1, int(round(smooth_s / (grid[1] - grid[0]))))
    if w > 1:
        kern = np.ones(w) / w
        for ax in range(2):
            padded = np.pad(drift[:, ax], (w // 2, w - 1 - w // 2), mode="edge")
            drift[:, ax] = np.convolve(padded, kern, mode="valid")
    drift -= drift[0]
    return grid, drift


def compare(rec: Recording, params: QuadParams | None = None, drift_from=None) -> float:
    """RMS (m) of the 3-D position difference between model and recording.

    ``drift_from``: other recordings to estimate the common drift from (held out: pass
    recordings other than ``rec``); None compares the bare model.
    """
    p = model_on_recording(rec, params)
    if drift_from:
        g, d = common_drift(list(drift_from), params)
        dr = np.stack([np.interp(rec.t, g, d[:, k]) for k in range(3)], axis=1)
        p = p + dr - dr[0]
    err = p - rec.pos
    return float(math.sqrt(np.mean(np.sum(err * err, axis=1))))


def fidelity_report(data_dir=None, params: QuadParams | None = None) -> dict[str, dict[str, float]]:
    """Per file: ``bare`` RMS and ``held_out_drift`` RMS (drift from the other three files)."""
    d = Path(data_dir) if data_dir is not None else default_data_dir()
    recs = [load_recording(d / f"{name}.csv") for name in MANOEUVRES]
    out = {}
    for rec in recs:
        others = [r for r in recs if r.name != rec.name]
        out[rec.name] = {"bare": compare(rec, params),
                         "held_out_drift": compare(rec, params, drift_from=others)}
    return out
