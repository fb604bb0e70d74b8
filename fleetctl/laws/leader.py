"""Virtual-leader trajectories (2.35)/(3.15), analytic in t (no integration, no eval).

``LeaderTrajectory(kind-spec, p0, v0)`` gives p_0(t), v_0(t) = ṗ_0, a_0(t) = v̇_0 = f(t, p_0, v_0)
[m, m/s, m/s²; mission frame], t in seconds from the mission start. Kinds (mission
``leader.acceleration.kind``, :mod:`fleetctl.mission.schema`):

* ``none``: constant velocity, p_0 = p0 + v0 t (Theorems 3.2, 3.5, 4.2, 4.4).
* ``constant``: constant acceleration c: v_0 = v0 + c t, p_0 = p0 + v0 t + ½ c t².
* ``turn``: the velocity rotates about +z at ω [rad/s]: v_0(t) = R(ωt) v0 (x, y components;
  z keeps v0_z), p_0 = p0 + (1/ω)[[sin ωt, cos ωt − 1], [1 − cos ωt, sin ωt]] v0_xy, a_0 = ω J v_0.
  A circle of radius |v0_xy|/ω; e.g. p0 = (0, 1), v0 = (−1, 0), ω = 1 gives the unit circle with
  v_0 = (−cos t, −sin t) (Examples 3.3, 3.7-like). In 1-D the x component of the 2-D motion of
  (v0, 0) is used: v_0 = v0 cos ωt, a_0 = −v0 ω sin ωt (Example 3.4: f = −sin t with v0 = ω = 1).
* ``sinusoid``: a_0 = A sin(Ω t + φ), Ω = 2π·frequency, per axis (A and φ scalars or (n,)):
  v_0 = v0 + (A/Ω)(cos φ − cos(Ωt + φ)), p_0 = p0 + v0 t + (A/Ω) t cos φ − (A/Ω²)(sin(Ωt+φ) − sin φ).
  Example 3.7's f = (−5 sin t, −cos t) is A = (5, 1), Ω = 1, φ = (π, −π/2) (per-axis phase).
* ``waypoints``: from p0 through ``points`` in order, stopping at each, along straight
  segments with a smooth speed profile: on a segment of length L the speed rises from 0 to
  V = min(speed, sqrt(2 a_max L/π)) as V/2 (1 − cos(π τ/T_r)) over T_r = π V/(2 a_max), cruises,
  and falls back symmetrically; the acceleration is continuous with ‖a_0‖ ≤ a_max. Holds at
  the last point (v_0 = a_0 = 0). ``velocity`` of the leader is ignored for this kind (it starts
  at rest). With ``corners: arc`` the leader does not stop at the intermediate points: it
  ramps up once (the same cosine profile) on the first segment, cruises at one speed V, turns
  each corner on the circular arc of radius R = V²/a_max tangent to both segments (so
  ‖a_0‖ = a_max on the arcs, 0 on the straights), and ramps down once onto the last point. V is
  ``speed`` lowered, if needed, so that on every segment the arcs' tangent lengths
  R tan(θ/2) (θ the turn angle) and the ramps fit; p_0 and v_0 are continuous, a_0 jumps at the
  arcs' ends. A reversal (θ = 180°) cannot be turned on an arc: use ``corners: stop``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleetctl.state import LeaderState


def _ramp(V: float, tr: float, x: float, up: bool) -> tuple[float, float, float]:
    """The cosine speed ramp between rest and V over tr seconds, x in [0, tr] from its start:
    (distance covered [m], speed [m/s], acceleration along the path [m/s²]); ``up`` from rest
    to V, else from V to rest. ‖a‖ peaks at V π / (2 tr)."""
    w = math.pi / tr
    if up:
        return V / 2 * (x - math.sin(w * x) / w), V / 2 * (1 - math.cos(w * x)), V / 2 * w * math.sin(w * x)
    return V / 2 * (x + math.sin(w * x) / w), V / 2 * (1 + math.cos(w * x)), -V / 2 * w * math.sin(w * x)


@dataclass(frozen=True)
class _Segment:
    t0: float
    start: np.ndarray
    direction: np.ndarray
    length: float
    vmax: float
    t_ramp: float
    t_cruise: float

    @property
    def duration(self) -> float:
        return 2 * self.t_ramp + self.t_cruise


class LeaderTrajectory:
    """Analytic leader motion. ``state(t) -> LeaderState``; ``states(ts) -> (p, v, a)`` (T, n).

    Args:
        accel: the mission's ``leader.acceleration`` model (has ``kind`` and its parameters), or
            a dict with the same keys.
        p0: (n,) initial position [m]; v0: (n,) initial velocity [m/s] (default 0).
    """

    def __init__(self, accel, p0, v0=None):
        get = (lambda k, d=None: accel.get(k, d)) if isinstance(accel, dict) else (lambda k, d=None: getattr(accel, k, d))
        self.kind = get("kind", "none")
        self.p0 = np.asarray(p0, float).reshape(-1)
        n = self.p0.shape[0]
        self.v0 = np.zeros(n) if v0 is None else np.asarray(v0, float).reshape(-1)
        if self.v0.shape != (n,):
            raise ValueError(f"leader velocity has {self.v0.size} components, position {n}")
        self.n = n
        if self.kind == "constant":
            self.c = np.asarray(get("value"), float).reshape(n)
        elif self.kind == "turn":
            self.w = float(get("angular_rate"))
        elif self.kind == "sinusoid":
            self.A = np.broadcast_to(np.asarray(get("amplitude"), float), (n,)).copy()
            self.Om = 2 * math.pi * float(get("frequency"))
            self.phase = np.broadcast_to(np.asarray(get("phase", 0.0), float), (n,)).copy()
        elif self.kind == "waypoints":
            pts = [np.asarray(q, float).reshape(n) for q in get("points")]
            if (get("corners", "stop") or "stop") == "arc":
                self._build_arcs(pts, float(get("speed")), float(get("max_accel", 0.5)))
            else:
                self._build_waypoints(pts, float(get("speed")), float(get("max_accel", 0.5)))
        elif self.kind != "none":
            raise ValueError(f"unknown leader acceleration kind {self.kind!r}")

    # -- waypoints
    def _build_waypoints(self, points, speed, amax):
        segs = []
        t = 0.0
        cur = self.p0
        for q in points:
            d = q - cur
            L = float(np.linalg.norm(d))
            if L <= 1e-12:
                cur = q
                continue
            V = min(speed, math.sqrt(2.0 * amax * L / math.pi))
            tr = math.pi * V / (2.0 * amax)
            tc = max(0.0, (L - V * tr) / V)
            segs.append(_Segment(t, cur, d / L, L, V, tr, tc))
            t += 2 * tr + tc
            cur = q
        self.segments = segs
        self.t_end = t
        self.p_end = cur

    def _build_arcs(self, points, speed, amax):
        """``corners: arc``: pieces (t0, duration, kind, data) of one ramp-up, straights and
        tangent arcs at constant speed V, one ramp-down (see the module docstring)."""
        pts = [self.p0]
        for q in points:  # drop repeated points (zero-length segments)
            if float(np.linalg.norm(q - pts[-1])) > 1e-12:
                pts.append(q)
        self.pieces = []
        self.p_end = pts[-1]
        if len(pts) < 2:
            self.t_end = 0.0
            return
        m = len(pts) - 1
        L = np.array([float(np.linalg.norm(pts[j + 1] - pts[j])) for j in range(m)])
        u = [(pts[j + 1] - pts[j]) / L[j] for j in range(m)]
        # turn angle at each inner point; tangent length per unit V² is tan(θ/2)/a_max
        tanh_ = np.zeros(m + 1)
        for k in range(1, m):
            c = float(np.clip(np.dot(u[k - 1], u[k]), -1.0, 1.0))
            th = math.acos(c)
            if th > math.pi - 1e-6:
                raise ValueError(f"leader waypoints: the path reverses at point {k} "
                                 "(a 180° turn has no tangent arc); use corners: stop")
            tanh_[k] = math.tan(th / 2)
        ramp = math.pi / (4 * amax)  # ramp distance per unit V² (V t_r / 2, t_r = π V / (2 a_max))
        need = np.array([(tanh_[j] + tanh_[j + 1]) / amax + (ramp if j == 0 else 0.0) + (ramp if j == m - 1 else 0.0)
                         for j in range(m)])
        V = speed
        with np.errstate(divide="ignore"):
            fit = np.where(need > 0, np.sqrt(L / np.where(need > 0, need, 1.0)), np.inf)
        V = float(min(V, fit.min()))
        R = V * V / amax
        tr = math.pi * V / (2 * amax)
        t = 0.0
        for j in range(m):
            a_in = R * tanh_[j]          # this segment starts after the previous arc
            a_out = R * tanh_[j + 1]     # and ends where the next arc begins
            start = pts[j] + a_in * u[j]
            length = L[j] - a_in - a_out
            if j == 0:  # ramp up from rest
                self.pieces.append((t, tr, "up", (start, u[j], V, tr)))  # (t0 [s], duration [s], kind, data)
                t += tr
                start = start + (V * tr / 2) * u[j]
                length -= V * tr / 2
            tail = V * tr / 2 if j == m - 1 else 0.0
            cruise = float(max(0.0, length - tail) / V)
            if cruise > 0:
                self.pieces.append((t, cruise, "line", (start, u[j], V)))
                t += cruise
            if j == m - 1:  # ramp down onto the last point
                self.pieces.append((t, tr, "down", (pts[-1] - (V * tr / 2) * u[j], u[j], V, tr)))
                t += tr
            else:  # the arc around point j + 1
                k = j + 1
                th = 2 * math.atan(tanh_[k])
                if th > 1e-12:
                    A = pts[k] - a_out * u[j]
                    perp = u[k] - float(np.dot(u[k], u[j])) * u[j]
                    mvec = perp / float(np.linalg.norm(perp))
                    C = A + R * mvec
                    dur = R * th / V
                    self.pieces.append((t, dur, "arc", (C, -mvec, u[j], R, V)))
                    t += dur
        self.t_end = t

    def _piece_state(self, kind, data, tau):
        if kind == "line":
            start, d, V = data
            return start + V * tau * d, V * d, np.zeros_like(d)
        if kind == "arc":
            C, e1, e2, R, V = data
            ph = V * tau / R
            c, s_ = math.cos(ph), math.sin(ph)
            return C + R * (c * e1 + s_ * e2), V * (-s_ * e1 + c * e2), -(V * V / R) * (c * e1 + s_ * e2)
        start, d, V, tr = data
        s, sp, acc = _ramp(V, tr, min(tau, tr), kind == "up")
        return start + s * d, sp * d, acc * d

    def _seg_state(self, seg: _Segment, tau: float):
        V, tr, tc = seg.vmax, seg.t_ramp, seg.t_cruise
        if tau < tr:
            s, sp, acc = _ramp(V, tr, tau, True)
        elif tau < tr + tc:
            s = V * tr / 2 + V * (tau - tr)
            sp, acc = V, 0.0
        else:
            s, sp, acc = _ramp(V, tr, min(tau - tr - tc, tr), False)
            s = V * tr / 2 + V * tc + s
        d = seg.direction
        return seg.start + s * d, sp * d, acc * d

    # -- evaluation
    def state(self, t: float) -> LeaderState:
        t = float(t)
        n = self.n
        k = self.kind
        if k == "none":
            return LeaderState(self.p0 + self.v0 * t, self.v0.copy(), np.zeros(n))
        if k == "constant":
            return LeaderState(self.p0 + self.v0 * t + 0.5 * self.c * t * t, self.v0 + self.c * t, self.c.copy())
        if k == "sinusoid":
            A, Om, ph = self.A, self.Om, self.phase
            a = A * np.sin(Om * t + ph)
            v = self.v0 + (A / Om) * (np.cos(ph) - np.cos(Om * t + ph))
            p = self.p0 + self.v0 * t + (A / Om) * t * np.cos(ph) - (A / Om**2) * (np.sin(Om * t + ph) - np.sin(ph))
            return LeaderState(p, v, a)
        if k == "turn":
            return self._turn(t)
        # waypoints
        if hasattr(self, "pieces"):  # corners: arc
            for t0, dur, kind, data in self.pieces:
                if t < t0 + dur:
                    p, v, a = self._piece_state(kind, data, max(0.0, t - t0))
                    return LeaderState(p, v, a)
            return LeaderState(self.p_end.copy(), np.zeros(n), np.zeros(n))
        for seg in self.segments:
            if t < seg.t0 + seg.duration:
                p, v, a = self._seg_state(seg, max(0.0, t - seg.t0))
                return LeaderState(p, v, a)
        return LeaderState(self.p_end.copy(), np.zeros(n), np.zeros(n))

    def _turn(self, t: float) -> LeaderState:
        n, w = self.n, self.w
        vx = float(self.v0[0])
        vy = float(self.v0[1]) if n >= 2 else 0.0
        c, s = math.cos(w * t), math.sin(w * t)
        v2 = np.array([c * vx - s * vy, s * vx + c * vy])
        if abs(w) > 1e-12:
            dx = (s * vx + (c - 1.0) * vy) / w
            dy = ((1.0 - c) * vx + s * vy) / w
        else:
            dx, dy = vx * t, vy * t
        a2 = w * np.array([-v2[1], v2[0]])
        p = self.p0.copy()
        v = self.v0.copy()
        a = np.zeros(n)
        p[0] += dx
        v[0] = v2[0]
        a[0] = a2[0]
        if n >= 2:
            p[1] += dy
            v[1] = v2[1]
            a[1] = a2[1]
        if n == 3:
            p[2] += self.v0[2] * t
        return LeaderState(p, v, a)

    def states(self, ts):
        """(p, v, a), each (T, n), at the times ts (T,)."""
        out = [self.state(t) for t in np.asarray(ts, float).reshape(-1)]
        return (np.array([o.p for o in out]), np.array([o.v for o in out]), np.array([o.a for o in out]))


def leader_from_mission(mission) -> LeaderTrajectory | None:
    """The mission's leader trajectory, or None without a ``leader`` section."""
    L = mission.model.leader
    if L is None:
        return None
    return LeaderTrajectory(L.acceleration, L.position, L.velocity)
