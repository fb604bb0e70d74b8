"""Where the fleet state comes from and where setpoints go, in the mission frame.

- :class:`Snapshot` (frozen): the fleet as read at one instant (and, after a state filter,
  as estimated), with the raw telemetry, the estimate's uncertainty and a simulator's ground
  truth beside it when there is one.
- :class:`TelemetryStates`: reads every vehicle's latest telemetry from the link and converts
  it to the mission frame (:mod:`fleetctl.link.frames`); remembers the newest snapshot.
- State filters between telemetry and the law (``estimate(snapshot, now) -> snapshot``,
  ``commanded(idx, acc3, now)``): :class:`RawTelemetry` (the identity) and
  :class:`KalmanStates`, one small Kalman filter per vehicle and axis, vectorised over the
  fleet, with the commanded acceleration as its input and the autopilot's estimate error
  modelled as first-order Gauss-Markov processes (:class:`EstimateErrorModel`, measured on PX4
  SIH: docs/px4_reference.md). Its steps are pure functions (:func:`kf_predict`,
  :func:`kf_update`) of arrays and times passed in; the same code runs in ``fleetctl run`` and
  in an onboard agent.
- :class:`LinkSetpoints`: position / velocity / acceleration setpoints in mission ENU to each
  vehicle's own local NED frame.

Where the next steps plug in: a decentralised agent reads its own vehicle from telemetry and
its neighbours from a radio: another source with :meth:`TelemetryStates.read`'s contract;
several MAVLink networks: the keys are (link, sysid) already.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from fleetctl.link import frames
from fleetctl.runtime._kf_kernel import kf_step


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The fleet at one read, agent order.

    Attributes:
        p3: (N, 3) positions [m; mission ENU]. v3: (N, 3) velocities [m/s; mission ENU].
        hb_t, pos_t, rx_t: (N,) run-clock times [s] of each vehicle's newest HEARTBEAT,
            position, and message of any kind.
        p3_raw, v3_raw: (N, 3) the telemetry itself (the autopilot's estimate) when ``p3``,
            ``v3`` come from a state filter; None for raw telemetry.
        sigma_p3: (N, 3) standard deviation of ``p3``'s error per axis [m] from the state
            filter's model, None without one.
        p3_true, v3_true: (N, 3) a simulator's ground truth (HIL_STATE_QUATERNION) [m, m/s;
            mission ENU], NaN rows for vehicles that send none; None when none does. For
            records and summaries only, never for control.
    """

    p3: np.ndarray
    v3: np.ndarray
    hb_t: np.ndarray
    pos_t: np.ndarray
    rx_t: np.ndarray
    p3_raw: np.ndarray | None = None
    v3_raw: np.ndarray | None = None
    sigma_p3: np.ndarray | None = None
    p3_true: np.ndarray | None = None
    v3_true: np.ndarray | None = None

    @property
    def telemetry_p3(self) -> np.ndarray:
        """(N, 3) the positions as the vehicles reported them [m; mission ENU]."""
        return self.p3 if self.p3_raw is None else self.p3_raw

    @property
    def telemetry_v3(self) -> np.ndarray:
        """(N, 3) the velocities as the vehicles reported them [m/s; mission ENU]."""
        return self.v3 if self.v3_raw is None else self.v3_raw


_NAN7 = (float("nan"),) * 7


class TelemetryStates:
    """Fleet states from the link's telemetry of ``keys``; ``origin_enu`` (N, 3) [m] is each
    vehicle's local origin in the mission frame, ``ref`` the mission frame's geodetic origin
    (places a simulator's ground truth; None: no truth). :attr:`latest` is the newest snapshot
    read (the summary's final velocities come from it, whichever phase read it last).

    ``read(now)``: with the run-clock time ``now`` [s], the ground truth (when vehicles send
    it) is extrapolated from its sample time to ``now`` with its velocity (≤ 1 sample period).
    """

    def __init__(self, link, keys, origin_enu: np.ndarray, ref=None):
        self.link = link
        self.keys = tuple(keys)
        self.origin_enu = origin_enu
        self.ref = ref
        self.latest: Snapshot | None = None

    def read(self, now: float | None = None) -> Snapshot:
        n = len(self.keys)
        vs = self.link.vehicles
        tels = [vs[k] for k in self.keys]
        # one conversion for the fleet (not n row assignments: per-row numpy writes cost
        # ~1 ms at 250 vehicles): position, velocity and the three times in one (n, 9) array
        rows = np.array([(*t.pos_ned, *t.vel_ned, t.heartbeat_t, t.pos_t, t.last_rx_t) for t in tels],
                        dtype=float).reshape(n, 9)
        pos, vel = rows[:, 0:3].copy(), rows[:, 3:6].copy()
        hb, pt, rx = rows[:, 6].copy(), rows[:, 7].copy(), rows[:, 8].copy()
        truth = None
        if self.ref is not None:
            geo = [getattr(t, "truth_geo", None) for t in tels]
            if any(g is not None for g in geo):
                truth = np.array([(*g, *t.truth_vel_ned, t.truth_t) if g is not None else _NAN7
                                  for g, t in zip(geo, tels)], dtype=float).reshape(n, 7)
        p3_true = v3_true = None
        if truth is not None:
            p3_true = frames.geo_to_mission(self.ref, truth[:, 0], truth[:, 1], truth[:, 2])
            v3_true = frames.ned_to_enu(truth[:, 3:6])
            if now is not None:
                age = np.clip(now - truth[:, 6], 0.0, 0.25)
                p3_true = p3_true + v3_true * np.where(np.isfinite(age), age, 0.0)[:, None]
        snap = Snapshot(frames.local_to_mission(pos, self.origin_enu), frames.ned_to_enu(vel), hb, pt, rx,
                        p3_true=p3_true, v3_true=v3_true)
        self.latest = snap
        return snap


class RawTelemetry:
    """The identity state filter: the law sees the telemetry as it came."""

    def estimate(self, snap: Snapshot, now: float) -> Snapshot:
        return snap

    def commanded(self, idx, acc3, now: float) -> None:
        pass


@dataclass(frozen=True)
class EstimateErrorModel:
    """The autopilot's estimate error (estimate − truth) per mission axis (east, north, up), each
    a first-order Gauss-Markov process: standard deviation σ, correlation time τ.

    Attributes:
        pos_sigma [m], pos_tau [s], vel_sigma [m/s], vel_tau [s]: (3,) tuples, ENU.

    :meth:`tuned` / :meth:`px4_default`: PX4 SIH's measured values (60 s hovers, median of 12
    flights; docs/px4_reference.md "The estimate error"), for vehicles facing north as PX4
    boots them (east is the body's worse y axis).
    """

    pos_sigma: tuple = (0.065, 0.044, 0.131)
    pos_tau: tuple = (1.4, 2.7, 4.7)
    vel_sigma: tuple = (0.135, 0.054, 0.110)
    vel_tau: tuple = (1.3, 1.5, 2.3)

    @classmethod
    def tuned(cls) -> "EstimateErrorModel":
        """EKF2 matched to SIH's IMU noise (EKF2_ACC_NOISE 1.0, EKF2_GYR_NOISE 0.09)."""
        return cls()

    @classmethod
    def px4_default(cls) -> "EstimateErrorModel":
        """PX4's default EKF2 tuning on SIH (the badly tuned estimator)."""
        return cls(pos_sigma=(0.222, 0.097, 0.268), pos_tau=(3.9, 4.5, 9.3),
                   vel_sigma=(0.314, 0.131, 0.156), vel_tau=(3.1, 3.4, 4.1))

    @classmethod
    def named(cls, name: str) -> "EstimateErrorModel":
        return {"tuned": cls.tuned, "px4-default": cls.px4_default}[name]()


@dataclass(frozen=True)
class FilterParams:
    """Attributes:
        model: the estimate-error model (:class:`EstimateErrorModel`).
        accel_noise: (3,) spectral density q of the white acceleration the commanded one does
            not explain, per axis [m²/s³] (the actuation's error: lag, drag left over, the
            vertical loop); q·T is the velocity variance it adds over T seconds.
        max_predict_s: a vehicle whose telemetry is older than this is not predicted further
            (its estimate freezes; the watchdog deals with it) [s].
        position: ``"telemetry"``: the position out is the telemetry's, brought to ``now`` with
            the filtered velocity (latency only); ``"filter"``: the filter's own position. On
            the PX4 SIH recordings the filter's velocity error is 23 % below the telemetry's but
            its position error 10 % above (benchmarks/px4/filter_eval.py), hence the default.
    """

    model: EstimateErrorModel = field(default_factory=EstimateErrorModel)
    accel_noise: tuple = (0.05, 0.05, 0.2)
    max_predict_s: float = 1.0
    position: str = "telemetry"


def kf_transition(dt: np.ndarray, pos_tau: np.ndarray, vel_tau: np.ndarray):
    """State transition of the per-axis model over ``dt`` (N,) [s] for correlation times (3,)
    [s]: returns (F (N, 3, 4, 4), B (N, 3, 4)) with x' = F x + B a for the state
    x = (p, v, e_p, e_v) [m, m/s, m, m/s] and a constant acceleration a [m/s²] over dt.
    (:func:`kf_predict` applies the same matrices entry by entry.)"""
    n = dt.shape[0]
    F = np.zeros((n, 3, 4, 4))
    d = dt[:, None]
    F[:, :, 0, 0] = 1.0
    F[:, :, 0, 1] = d
    F[:, :, 1, 1] = 1.0
    F[:, :, 2, 2] = np.exp(-d / pos_tau)
    F[:, :, 3, 3] = np.exp(-d / vel_tau)
    B = np.zeros((n, 3, 4))
    B[:, :, 0] = 0.5 * d * d
    B[:, :, 1] = d
    return F, B


def kf_process_noise(dt: np.ndarray, q: np.ndarray, model: EstimateErrorModel) -> np.ndarray:
    """Process noise Q (N, 3, 4, 4) over ``dt`` (N,): the white acceleration of density ``q``
    (3,) on (p, v) and the exact Gauss-Markov increments σ²(1 − e^(−2dt/τ)) on (e_p, e_v)."""
    n = dt.shape[0]
    d = dt[:, None]
    qa = np.asarray(q, float)
    Q = np.zeros((n, 3, 4, 4))
    Q[:, :, 0, 0] = qa * d ** 3 / 3.0
    Q[:, :, 0, 1] = Q[:, :, 1, 0] = qa * d ** 2 / 2.0
    Q[:, :, 1, 1] = qa * d
    sp, tp = np.asarray(model.pos_sigma, float), np.asarray(model.pos_tau, float)
    sv, tv = np.asarray(model.vel_sigma, float), np.asarray(model.vel_tau, float)
    Q[:, :, 2, 2] = sp ** 2 * (1.0 - np.exp(-2.0 * d / tp))
    Q[:, :, 3, 3] = sv ** 2 * (1.0 - np.exp(-2.0 * d / tv))
    return Q


def kf_predict(x: np.ndarray, P: np.ndarray, a: np.ndarray, dt: np.ndarray, params: FilterParams):
    """Predict the per-vehicle, per-axis state over ``dt`` (N,) [s] with the commanded
    acceleration ``a`` (N, 3) [m/s²; ENU]: x' = F x + B a, P' = F P Fᵀ + Q
    (:func:`kf_transition`, :func:`kf_process_noise`), computed entry by entry (F is sparse).
    ``x`` (N, 3, 4) = (p, v, e_p, e_v) per axis, ``P`` (N, 3, 4, 4) its covariance. Pure:
    returns new (x, P)."""
    m = params.model
    d = dt[:, None]                                              # (N, 1)
    fp = np.exp(-d / np.asarray(m.pos_tau, float))               # (N, 3)
    fv = np.exp(-d / np.asarray(m.vel_tau, float))
    x2 = np.empty_like(x)
    x2[..., 0] = x[..., 0] + d * x[..., 1] + 0.5 * d * d * a
    x2[..., 1] = x[..., 1] + d * a
    x2[..., 2] = fp * x[..., 2]
    x2[..., 3] = fv * x[..., 3]
    # T = F P (rows), then P' = T Fᵀ (columns): F = [[1, d, 0, 0], [0, 1, 0, 0], [0, 0, fp, 0], [0, 0, 0, fv]]
    T = P.copy()
    T[..., 0, :] += d[..., None] * P[..., 1, :]
    T[..., 2, :] *= fp[..., None]
    T[..., 3, :] *= fv[..., None]
    P2 = T
    P2[..., :, 0] += d[..., None] * T[..., :, 1]
    P2[..., :, 2] *= fp[..., None]
    P2[..., :, 3] *= fv[..., None]
    qa = np.asarray(params.accel_noise, float)
    P2[..., 0, 0] += qa * d ** 3 / 3.0
    c = qa * d ** 2 / 2.0
    P2[..., 0, 1] += c
    P2[..., 1, 0] += c
    P2[..., 1, 1] += qa * d
    P2[..., 2, 2] += np.square(m.pos_sigma) * (1.0 - fp * fp)
    P2[..., 3, 3] += np.square(m.vel_sigma) * (1.0 - fv * fv)
    return x2, P2


# measurement: the autopilot's estimate = truth + its error, for position and velocity
_H = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
_R = 1e-6  # the telemetry is the estimate itself: float rounding only [m², m²/s²]


def kf_update(x: np.ndarray, P: np.ndarray, zp: np.ndarray, zv: np.ndarray):
    """Update with the telemetry: positions ``zp`` (N, 3) [m] and velocities ``zv`` (N, 3)
    [m/s] (ENU) of the autopilot's estimate, modelled as z = H x + noise, H = [[1, 0, 1, 0],
    [0, 1, 0, 1]] (truth + error), noise variance 1e-6. Pure: returns new (x, P)."""
    PH = np.stack([P[..., :, 0] + P[..., :, 2], P[..., :, 1] + P[..., :, 3]], axis=-1)  # P Hᵀ (N, 3, 4, 2)
    s11 = PH[..., 0, 0] + PH[..., 2, 0] + _R
    s12 = PH[..., 0, 1] + PH[..., 2, 1]
    s22 = PH[..., 1, 1] + PH[..., 3, 1] + _R
    det = s11 * s22 - s12 * s12
    y1 = zp - x[..., 0] - x[..., 2]
    y2 = zv - x[..., 1] - x[..., 3]
    w1 = (s22 * y1 - s12 * y2) / det                             # S⁻¹ y
    w2 = (s11 * y2 - s12 * y1) / det
    x2 = x + PH[..., 0] * w1[..., None] + PH[..., 1] * w2[..., None]
    # P' = P − PHᵀ S⁻¹ (PHᵀ)ᵀ, symmetrised
    i11, i12, i22 = s22 / det, -s12 / det, s11 / det
    A = PH[..., 0]                                               # (N, 3, 4)
    B = PH[..., 1]
    KA = A * i11[..., None] + B * i12[..., None]                  # K column 1 = PHᵀ S⁻¹ e1
    KB = A * i12[..., None] + B * i22[..., None]
    P2 = P - KA[..., :, None] * A[..., None, :] - KB[..., :, None] * B[..., None, :]
    P2 = 0.5 * (P2 + np.swapaxes(P2, -1, -2))
    return x2, P2


def kf_initial(zp: np.ndarray, zv: np.ndarray, model: EstimateErrorModel):
    """(x, P) of a filter started on the telemetry ``zp``, ``zv`` (N, 3): truth = telemetry,
    errors zero, each with the model's stationary variance (truth and error anti-correlated)."""
    n = zp.shape[0]
    x = np.zeros((n, 3, 4))
    x[:, :, 0] = zp
    x[:, :, 1] = zv
    sp2 = np.asarray(model.pos_sigma, float) ** 2
    sv2 = np.asarray(model.vel_sigma, float) ** 2
    P = np.zeros((n, 3, 4, 4))
    P[:, :, 0, 0] = P[:, :, 2, 2] = sp2
    P[:, :, 0, 2] = P[:, :, 2, 0] = -sp2
    P[:, :, 1, 1] = P[:, :, 3, 3] = sv2
    P[:, :, 1, 3] = P[:, :, 3, 1] = -sv2
    return x, P


class KalmanStates:
    """Per-vehicle Kalman filter of the truth behind the autopilot's estimate (see the module
    docstring), N vehicles, vectorised.

    Per axis the state is (p, v, e_p, e_v): the true position and velocity, driven by the
    commanded acceleration (:meth:`commanded`: what the setpoints ask of the vehicle, held until
    the next command) plus white noise, and the estimate's errors (Gauss-Markov). One predict
    and one update per tick (:meth:`estimate`), at the tick's time. Times are the run clock's,
    passed in. Vehicles without valid telemetry yet pass through raw.
    """

    def __init__(self, n: int, params: FilterParams = FilterParams(), compiled: bool = True):
        self.params = params
        self.compiled = compiled  # the fused numba kernel (_kf_kernel.kf_step); False: the numpy reference
        m = params.model
        # the kernel's model arguments (τ_p, τ_v, σ_p, σ_v, q per axis), made once, not per tick
        self._model_arrays = tuple(np.ascontiguousarray(v, dtype=float) for v in
                                   (m.pos_tau, m.vel_tau, m.pos_sigma, m.vel_sigma, params.accel_noise))
        self.x = np.zeros((n, 3, 4))
        self.P = np.zeros((n, 3, 4, 4))
        self.t = np.full(n, np.nan)          # (N,) time of the filter state [s]; NaN: not started
        self.meas_t = np.full(n, -np.inf)    # (N,) receive time of the last telemetry used [s]
        self.a = np.zeros((n, 3))            # (N, 3) commanded acceleration in force [m/s²]

    def commanded(self, idx, acc3: np.ndarray, now: float) -> None:
        """The acceleration (k, 3) [m/s²; ENU] the setpoints just sent to agents ``idx`` ask for
        (NaN components: 0), in force from the state's time (the tick's ``now``; the setpoints
        leave a few milliseconds later) until the next command."""
        self.a[np.asarray(idx)] = np.nan_to_num(np.asarray(acc3, float))

    def estimate(self, snap: Snapshot, now: float) -> Snapshot:
        """The fleet at ``now`` [s, run clock]: every running filter predicted to ``now`` under
        the acceleration in force, then updated with the vehicles' new telemetry (a sample is
        new when its ``pos_t`` is; it is brought from ``pos_t`` to ``now`` with its own
        velocity first, ≤ one telemetry period). Returns the snapshot with ``p3``, ``v3`` the
        filter's (``p3``: see :attr:`FilterParams.position`), the telemetry in ``p3_raw``,
        ``v3_raw`` and the position σ in ``sigma_p3``."""
        par = self.params
        zp, zv = snap.p3, snap.v3
        ok = np.all(np.isfinite(zp), axis=1) & np.all(np.isfinite(zv), axis=1)
        new = ok & (snap.pos_t > self.meas_t)
        age = np.clip(now - snap.pos_t, 0.0, par.max_predict_s)
        zp_now = zp + zv * np.where(np.isfinite(age), age, 0.0)[:, None]
        running = np.isfinite(self.t)
        start = new & ~running
        if self.compiled:
            # the fused kernel: predict every running filter, update those with new telemetry
            dt = np.clip(now - np.where(running, self.t, now), 0.0, par.max_predict_s)
            # contiguous float64 / bool arguments: one compiled signature (a strided view
            # would make numba compile another, ~1 s, on the first tick)
            kf_step(self.x, self.P, self.a, dt, running, new & running, np.ascontiguousarray(zp_now, float),
                    np.ascontiguousarray(zv, float), *self._model_arrays)
            self.t[running] = np.maximum(self.t[running], now)
        else:
            run = np.nonzero(running)[0]
            if run.size:
                dt = np.clip(now - self.t[run], 0.0, par.max_predict_s)
                self.x[run], self.P[run] = kf_predict(self.x[run], self.P[run], self.a[run], dt, par)
                self.t[run] = np.maximum(self.t[run], now)
            upd = np.nonzero(new & np.isfinite(self.t))[0]
            if upd.size:
                self.x[upd], self.P[upd] = kf_update(self.x[upd], self.P[upd], zp_now[upd], zv[upd])
        if start.any():
            i = np.nonzero(start)[0]
            self.x[i], self.P[i] = kf_initial(zp_now[i], zv[i], par.model)
            self.t[i] = now
        self.meas_t[new] = snap.pos_t[new]
        on = np.isfinite(self.t)
        p3, v3 = zp_now.copy(), zv.copy()
        p3[~ok] = zp[~ok]
        sig = np.full(zp.shape, np.nan)
        v3[on] = self.x[on, :, 1]
        if par.position == "filter":
            p3[on] = self.x[on, :, 0]
            sig[on] = np.sqrt(np.maximum(self.P[on, :, 0, 0], 0.0))
        else:  # the telemetry's, brought to now; its error is the model's stationary σ
            sig[on] = np.asarray(par.model.pos_sigma, float)
        return replace(snap, p3=p3, v3=v3, p3_raw=zp, v3_raw=zv, sigma_p3=sig)


def make_state_filter(kind: str, n: int, model: str = "tuned"):
    """The state filter ``flight.state_filter`` names (``kalman`` | ``raw``) for n vehicles,
    with the estimate-error model ``model`` (``tuned`` | ``px4-default``)."""
    if kind == "raw":
        return RawTelemetry()
    return KalmanStates(n, FilterParams(model=EstimateErrorModel.named(model)))


class LinkSetpoints:
    """Setpoints in the mission frame to the vehicles ``keys`` (agent order).

    ``send(idx, pos3=, vel3=, acc3=)``: for agents ``idx`` (k,), positions (k, 3) [m; mission
    ENU] go to each vehicle's local NED frame (its ``origin_enu`` subtracted), velocities and
    accelerations (k, 3) [m/s, m/s²; ENU] are rotated to NED; NaN components stay unset.
    """

    def __init__(self, link, keys, origin_enu: np.ndarray):
        self.link = link
        self.keys = tuple(keys)
        self.origin_enu = origin_enu

    def send(self, idx, *, pos3=None, vel3=None, acc3=None) -> float | None:
        """Returns the link's ``time.perf_counter()`` of the last packet out (None: unknown)."""
        keys = [self.keys[i] for i in idx]
        return self.link.send_setpoints(keys, pos=None if pos3 is None else frames.mission_to_local(pos3, self.origin_enu[idx]),
                                 vel=None if vel3 is None else frames.enu_to_ned(vel3),
                                 acc=None if acc3 is None else frames.enu_to_ned(acc3))
