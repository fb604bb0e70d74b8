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

The recordings also contain a slow horizontal drift of a few metres that no setpoint asked
for, with the same time course in every file (time-locked to the procedure, not a response
to the manoeuvre; see ``docs/mock_fidelity.md``). It behaves like a gust building up from the
west: :func:`fit_common_wind` fits ONE wind profile (knots every second) shared by the four
files, stored in :data:`PX4_SIH_WIND_KNOTS`; :func:`fidelity_report` also gives a held-out
figure (wind fitted on three files, tested on the fourth) and the bare still-air figure.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .params import QuadParams
from .quad import QuadBank
from .setpoints import Setpoints

__all__ = ["MANOEUVRES", "Recording", "load_recording", "fly", "compare", "default_data_dir", "fidelity_report", "fly_many", "models_on_recordings", "fit_common_wind",
           "wind_sensitivities", "compare_many", "load_all", "PX4_SIH_WIND_KNOTS", "WIND_KNOTS_T"]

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


WIND_KNOTS_T = np.arange(-4.0, 12.0 + 1e-9, 1.0)  # s, relative to the first segment's start


def _wind_at(knots: np.ndarray | None, t: float, out: np.ndarray) -> np.ndarray:
    """Piecewise-linear wind (V, 3) at time t from knots (V, K, 3) at WIND_KNOTS_T; 0 before."""
    if knots is None or t < WIND_KNOTS_T[0]:
        out[:] = 0.0
        return out
    x = (t - WIND_KNOTS_T[0]) / (WIND_KNOTS_T[1] - WIND_KNOTS_T[0])
    j = min(int(x), knots.shape[1] - 2)
    f = min(x - j, 1.0)
    np.multiply(knots[:, j, :], 1.0 - f, out=out)
    out += f * knots[:, j + 1, :]
    return out


def fly_many(names: list[str], params: QuadParams | None = None, physics_hz: float = 250.0,
             setpoint_hz: float = 20.0, wind_knots: np.ndarray | None = None):
    """Fly several manoeuvres at once, one vehicle each (a bank of len(names) vehicles).

    ``params`` fields may be (len(names),) arrays. ``wind_knots`` (V, K, 3) NED m/s: optional
    per-vehicle wind, piecewise linear through the knots at :data:`WIND_KNOTS_T` (zero before
    the first, i.e. during takeoff). Returns (t (T,), pos (T, V, 3) NED m), with t = 0 at the
    start of the first segment. All manoeuvres must have the same total duration.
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
    wbuf = np.zeros((nv, 3))
    n2 = int(round(2 * physics_hz))
    sp.vel[:] = np.nan                        # 2 s more in Hold at the takeoff point
    for k in range(n2):
        bank.step(dt, sp, _wind_at(wind_knots, -4.0 + k * dt, wbuf))
    sp.pos[:] = np.nan                        # offboard, zero velocity, 2 s
    sp.vel[:] = 0.0
    for k in range(n2):
        bank.step(dt, sp, _wind_at(wind_knots, -2.0 + k * dt, wbuf))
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
        bank.step(dt, sp, _wind_at(wind_knots, k * dt, wbuf))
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


def wind_sensitivities(recs: list[Recording], params: QuadParams | None = None, axes=(0, 1)):
    """Linearised response of each recording's manoeuvre to a common wind profile.

    Flies, in one bank, every recording's manoeuvre without wind and once per wind basis
    function (a unit hat at one knot of :data:`WIND_KNOTS_T` on one of ``axes``).
    Returns (base, S): base[f] (T_f, 3) the windless model at the recording's times
    (relative to its first sample) and S[f] (T_f * 3, B) the change per unit basis weight.
    """
    K = WIND_KNOTS_T.size
    basis = []
    for a in axes:
        for k in range(K):
            w = np.zeros((K, 3))
            w[k, a] = 1.0
            basis.append(w)
    names, knots = [], []
    for rec in recs:
        names.append(rec.name)
        knots.append(np.zeros((K, 3)))
        for w in basis:
            names.append(rec.name)
            knots.append(w)
    tm, pm = fly_many(names, params, wind_knots=np.array(knots))
    base, S = [], []
    nb = len(basis)
    for f, rec in enumerate(recs):
        idx = f * (nb + 1)
        p0 = _resample(tm, pm[:, idx], rec.t)
        p0 -= p0[0]
        cols = []
        for b in range(nb):
            pb = _resample(tm, pm[:, idx + 1 + b], rec.t)
            pb -= pb[0]
            cols.append((pb - p0).reshape(-1))
        base.append(p0)
        S.append(np.array(cols).T)
    return base, S


def fit_common_wind(recs: list[Recording], params: QuadParams | None = None,
                    smooth: float = 10.0, ridge: float = 0.1, axes=(0, 1), _sens=None):
    """Least-squares wind profile (K, 3) NED m/s, one for all ``recs`` together.

    Minimises sum over recordings of |model(wind) - recorded|^2 (linearised about no wind)
    + smooth * sum |w_k+1 - w_k|^2 + ridge^2 * sum |w_k|^2 over the knots of
    :data:`WIND_KNOTS_T`, horizontal axes only by default.
    """
    base, S = _sens if _sens is not None else wind_sensitivities(recs, params, axes)
    K = WIND_KNOTS_T.size
    nb = S[0].shape[1]
    rows = []
    for blk in range(nb // K):
        for k in range(K - 1):
            r = np.zeros(nb)
            r[blk * K + k] = -1.0
            r[blk * K + k + 1] = 1.0
            rows.append(r)
    D = np.array(rows).reshape(-1, nb)
    A = np.vstack(S + [math.sqrt(smooth) * D, ridge * np.eye(nb)])
    y = np.concatenate([(rec.pos - b).reshape(-1) for rec, b in zip(recs, base)]
                       + [np.zeros(D.shape[0] + nb)])
    w, *_ = np.linalg.lstsq(A, y, rcond=None)
    knots = np.zeros((K, 3))
    for j, a in enumerate(axes):
        knots[:, a] = w[j * K:(j + 1) * K]
    return knots


def compare(rec: Recording, params: QuadParams | None = None, wind_knots=None) -> float:
    """RMS (m) of the 3-D position difference between the model and the recording.

    ``wind_knots`` (K, 3): fly with that wind profile (e.g. :data:`PX4_SIH_WIND_KNOTS`), by
    full nonlinear simulation; None flies in still air (the bare model).
    """
    return compare_many([rec], params, wind_knots)[0]


def compare_many(recs: list[Recording], params: QuadParams | None = None, wind_knots=None):
    """:func:`compare` for several recordings, flown together in one bank."""
    knots = None
    if wind_knots is not None:
        knots = np.broadcast_to(np.asarray(wind_knots, float), (len(recs),) + np.shape(wind_knots))
        knots = np.ascontiguousarray(knots)
    tm, pm = fly_many([r.name for r in recs], params, wind_knots=knots)
    out = []
    for v, rec in enumerate(recs):
        p = _resample(tm, pm[:, v, :], rec.t)
        err = (p - p[0]) - rec.pos
        out.append(float(math.sqrt(np.mean(np.sum(err * err, axis=1)))))
    return out


def load_all(data_dir=None) -> list[Recording]:
    """The four recordings of :data:`MANOEUVRES` from ``data_dir`` (default: the shared data)."""
    d = Path(data_dir) if data_dir is not None else default_data_dir()
    return [load_recording(d / f"{name}.csv") for name in MANOEUVRES]


def fidelity_report(data_dir=None, params: QuadParams | None = None) -> dict[str, dict[str, float]]:
    """Per file RMS (m): ``bare`` (still air), ``common_wind`` (the stored
    :data:`PX4_SIH_WIND_KNOTS`, fitted on all four files) and ``held_out_wind`` (a wind fitted
    on the other three files only)."""
    recs = load_all(data_dir)
    bare = compare_many(recs, params)
    common = compare_many(recs, params, PX4_SIH_WIND_KNOTS)
    base, S = wind_sensitivities(recs, params)
    out = {}
    for h, rec in enumerate(recs):
        idx = [f for f in range(len(recs)) if f != h]
        knots = fit_common_wind([recs[f] for f in idx], params,
                                _sens=([base[f] for f in idx], [S[f] for f in idx]))
        out[rec.name] = {"bare": bare[h], "common_wind": common[h],
                         "held_out_wind": compare(rec, params, knots)}
    return out


# PX4's default position/velocity gains (mc_pos_control params), the mock's defaults too
PX4_GAINS = dict(xy_p=0.95, z_p=1.0, xy_vel_p=1.8, xy_vel_i=0.4, xy_vel_d=0.2,
                 z_vel_p=4.0, z_vel_i=2.0, z_vel_d=0.0)

# Physical parameters fitted for the defaults (PX4's controller gains are kept at PX4's defaults)
FIT_FIELDS = ("drag_lin", "att_kappa2", "motor_tau_s")
# search box per field: SIH_KDV 0.5..1.5, kappa2 5..60, rotor lag 0.02..0.1 s, and PX4's
# documented ranges of the MPC_*_ACC gains (for fits that include them)
FIT_BOUNDS = {"drag_lin": (0.5, 1.5), "att_kappa2": (5.0, 60.0), "motor_tau_s": (0.02, 0.1),
              "xy_vel_p": (1.2, 5.0), "xy_vel_i": (0.0, 3.0), "xy_vel_d": (0.1, 2.0),
              "z_vel_p": (2.0, 15.0), "z_vel_i": (0.2, 3.0)}


def fit_params(recs: list[Recording] | None = None, start: QuadParams | None = None,
               maxfev: int = 100, log=None, fields=FIT_FIELDS):
    """Fit ``fields`` (default :data:`FIT_FIELDS`) to the recordings (Nelder-Mead, log space).

    For each candidate the common wind is solved by linear least squares (variable
    projection, :func:`fit_common_wind`); the cost is sum(RMS_f^2) + 4 max(RMS_f)^2 over the
    files, using the linearised wind response. Returns (QuadParams, per-file RMS). About 5 s
    per evaluation on one core: minutes, not for tests.
    """
    from scipy.optimize import minimize

    recs = recs if recs is not None else load_all()
    start = start if start is not None else QuadParams()
    fields = tuple(fields)
    x0 = np.array([getattr(start, f) for f in fields], float)
    lo = np.array([FIT_BOUNDS[f][0] for f in fields])
    hi = np.array([FIT_BOUNDS[f][1] for f in fields])

    def make(z):
        x = np.clip(x0 * np.exp(z), lo, hi)
        return dataclasses.replace(start, **dict(zip(fields, map(float, x))))

    def rms_of(P):
        base, S = wind_sensitivities(recs, P)
        k = fit_common_wind(recs, P, _sens=(base, S))
        w = np.concatenate([k[:, 0], k[:, 1]])
        return [float(np.sqrt(np.mean(np.sum((b + (s @ w).reshape(-1, 3) - r.pos) ** 2, 1))))
                for r, b, s in zip(recs, base, S)]

    def cost(z):
        r = rms_of(make(z))
        c = sum(v * v for v in r) + 4 * max(r) ** 2
        if log:
            log(f"{c:.4f} {np.round(r, 3)}")
        return c

    nz = len(fields)
    res = minimize(cost, np.zeros(nz), method="Nelder-Mead",
                   options=dict(maxfev=maxfev, initial_simplex=np.vstack([np.zeros(nz), 0.3 * np.eye(nz)])))
    best = make(res.x)
    return best, rms_of(best)


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m sitl_mock.physics.fidelity",
                                 description="Compare the mock with the PX4 SIH recordings.")
    ap.add_argument("--data", default=None, help="directory of the px4_sih CSV files")
    ap.add_argument("--fit-wind", action="store_true",
                    help="print a freshly fitted common wind profile (for PX4_SIH_WIND_KNOTS)")
    ap.add_argument("--fit-params", type=int, metavar="MAXFEV", default=0,
                    help="fit FIT_FIELDS with scipy (MAXFEV evaluations) and print them")
    ap.add_argument("--fields", default=",".join(FIT_FIELDS),
                    help=f"comma-separated QuadParams fields to fit, from {sorted(FIT_BOUNDS)}")
    args = ap.parse_args(argv)
    try:
        if args.fit_params:
            fields = [f.strip() for f in args.fields.split(",") if f.strip()]
            bad = [f for f in fields if f not in FIT_BOUNDS]
            if bad:
                print(f"error: --fields: unknown field {bad[0]!r}")
                return 2
            best, rms = fit_params(load_all(args.data), start=QuadParams(**PX4_GAINS),
                                   maxfev=args.fit_params, log=print, fields=fields)
            print({f: round(getattr(best, f), 3) for f in fields}, np.round(rms, 3))
            return 0
        if args.fit_wind:
            k = fit_common_wind(load_all(args.data))
            print(np.array2string(np.round(k, 3), separator=", "))
            return 0
        rep = fidelity_report(args.data)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}")
        return 1
    print(f"{'file':12s} {'bare':>8s} {'common_wind':>12s} {'held_out_wind':>14s}")
    for name, r in rep.items():
        print(f"{name:12s} {r['bare']:8.3f} {r['common_wind']:12.3f} {r['held_out_wind']:14.3f}")
    return 0


# Common wind profile fitted on the four recordings with the default QuadParams
# (``python -m sitl_mock.physics.fidelity --fit-wind``); rows = WIND_KNOTS_T, NED m/s.
PX4_SIH_WIND_KNOTS = np.array([
    [-0.627, -0.166, 0.0], [-0.595, -0.141, 0.0], [-0.501, -0.065, 0.0], [-0.346, 0.061, 0.0],
    [-0.129, 0.225, 0.0], [0.031, 0.305, 0.0], [0.095, 0.248, 0.0], [0.036, 0.165, 0.0],
    [-0.033, 0.230, 0.0], [0.054, 0.344, 0.0], [0.340, 0.606, 0.0], [0.489, 0.962, 0.0],
    [0.493, 1.331, 0.0], [0.487, 1.682, 0.0], [0.487, 1.816, 0.0], [0.498, 1.794, 0.0],
    [0.502, 1.781, 0.0],
])


if __name__ == "__main__":
    raise SystemExit(_main())
