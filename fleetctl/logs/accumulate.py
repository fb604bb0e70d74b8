"""Streaming per-vehicle and fleet statistics over :class:`~fleetctl.logs.telemetry.Telemetry`.

:class:`FleetAccumulator` consumes chunks in time order and keeps, with memory bounded
independently of the log's length:

- per vehicle (:class:`VehicleTrack`): exact sample count, first/last time, path length
  (sum of ||Δp|| between consecutive position samples [m]), max speed (max ||v|| [m/s]), mode
  segments, and decimated series (at most ``cap`` rows each, by stride doubling) of positions,
  attitude and setpoints for the figures;
- for the fleet, on one time base of ticks every ``tick_dt`` seconds, each vehicle's latest
  sample at or before the tick, carried to the tick with its velocity (p + v·age; older than
  ``stale_s`` = not alive):
  min pair distance, velocity spread, connectivity of the proximity graph for the radius r
  (scalar, undirected) or r_i (per vehicle, directed), λ2, and the input ratio
  max_i m_i·||a_cmd,i|| / û_i of the commanded accelerations. Exact extrema over all ticks;
  a decimated tick series for the figures and the animation.

Metrics use the first ``dim`` ENU components (the mission's dimension; 3 without mission).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fleetctl import metrics
from fleetctl.logs.telemetry import ATT, POS, SP, Telemetry

_BATCH_N_MAX = 64  # vectorised (K, N, N) tick metrics up to this fleet size


class Decimator:
    """Bounded series: keeps rows whose arrival index is a multiple of ``stride``; when more than
    ``cap`` rows are held, every other one is dropped and the stride doubles."""

    def __init__(self, cap: int, dtype):
        self.cap = int(cap)
        self.buf = np.empty(self.cap, dtype)
        self.n = 0
        self.stride = 1
        self.seen = 0

    def extend(self, rows: np.ndarray) -> None:
        start = self.seen
        self.seen += rows.shape[0]
        while True:
            first = (-start) % self.stride
            sel = rows[first :: self.stride]
            if self.n + sel.shape[0] <= self.cap:
                self.buf[self.n : self.n + sel.shape[0]] = sel
                self.n += sel.shape[0]
                return
            kept = self.buf[: self.n : 2].copy()
            self.n = kept.shape[0]
            self.buf[: self.n] = kept
            self.stride *= 2

    @property
    def data(self) -> np.ndarray:
        return self.buf[: self.n]


@dataclass
class VehicleTrack:
    """Streaming statistics of one vehicle (see module docstring)."""

    vid: int
    cap: int = 20000
    samples: int = 0
    t_first: float = math.inf
    t_last: float = -math.inf
    path_length: float = 0.0
    max_speed: float = 0.0
    last_p: np.ndarray | None = None
    modes: list = field(default_factory=list)  # [[t_start, mode, armed]]
    n_mode_msgs: int = 0
    n_setpoints: int = 0

    def __post_init__(self):
        self.pos = Decimator(self.cap, POS)
        self.att = Decimator(self.cap, ATT)
        self.sp = Decimator(self.cap, SP)

    def add_pos(self, rows: np.ndarray) -> None:
        if rows.size == 0:
            return
        p = rows["p"]
        if self.last_p is not None:
            p_ext = np.concatenate([self.last_p[None], p])
        else:
            p_ext = p
        steps = np.linalg.norm(np.diff(p_ext, axis=0), axis=1)
        self.path_length += float(np.nansum(steps))
        sp = np.linalg.norm(rows["v"], axis=1)
        if np.isfinite(sp).any():
            self.max_speed = max(self.max_speed, float(np.nanmax(sp)))
        self.samples += rows.size
        self.t_first = min(self.t_first, float(rows["t"][0]))
        self.t_last = max(self.t_last, float(rows["t"][-1]))
        self.last_p = p[-1].copy()
        self.pos.extend(rows)

    def add_modes(self, rows: np.ndarray, max_segments: int = 10000) -> None:
        self.n_mode_msgs += rows.size
        for t, mode, armed in zip(rows["t"].tolist(), rows["mode"].tolist(), rows["armed"].tolist()):
            if not self.modes or self.modes[-1][1] != mode or self.modes[-1][2] != armed:
                if len(self.modes) < max_segments:
                    self.modes.append([t, mode, bool(armed)])

    def mode_names(self) -> list[str]:
        seen: list[str] = []
        for _, m, _ in self.modes:
            if m not in seen:
                seen.append(m)
        return seen


TICK_FIELDS = [("t", "f8"), ("n_alive", "i4"), ("min_sep", "f8"), ("vel_spread", "f8"),
               ("connected", "?"), ("lambda2", "f8"), ("input_ratio", "f8")]


class FleetAccumulator:
    """Consume :class:`Telemetry` chunks in time order (see module docstring).

    Args:
        vids: vehicle keys in agent order (row i of the fleet arrays is ``vids[i]``).
        tick_dt: fleet time-base step [s].
        radius: sensing radius r [m] (scalar) or r_i (N,), or None (no connectivity).
        mass: (N,) m_i [kg] for the input ratio (default 1).
        input_bound: (N,) û_i or None.
        dim: number of ENU components used by the fleet metrics (1, 2 or 3).
        stale_s: a vehicle's sample older than this at a tick makes it not alive there [s].
        cap: maximum rows kept per decimated series.
        t0: time origin of the tick grid (default: first sample).
    """

    def __init__(self, vids, *, tick_dt: float = 0.1, radius=None, mass=None, input_bound=None,
                 dim: int = 3, stale_s: float = 1.0, cap: int = 20000, tick_cap: int = 4000,
                 t0: float | None = None):
        self.vids = [int(v) for v in vids]
        self.index = {v: k for k, v in enumerate(self.vids)}
        N = len(self.vids)
        self.N = N
        self.tracks = {v: VehicleTrack(v, cap=cap) for v in self.vids}
        self.tick_dt = float(tick_dt)
        self.radius = None if radius is None else np.asarray(radius, float)
        self.directed = self.radius is not None and self.radius.ndim > 0 and not np.allclose(self.radius, self.radius.flat[0])
        self.mass = np.ones(N) if mass is None else np.broadcast_to(np.asarray(mass, float), (N,))
        self.bounds = None if input_bound is None else np.broadcast_to(np.asarray(input_bound, float), (N,))
        self.dim = int(dim)
        self.stale_s = float(stale_s)
        self.t0 = t0
        self.n_ticks = 0
        # carried latest state per vehicle
        self.last_t = np.full(N, -np.inf)
        self.last_p = np.full((N, 3), np.nan)
        self.last_v = np.full((N, 3), np.nan)
        self.last_a_t = np.full(N, -np.inf)
        self.last_a = np.full((N, 3), np.nan)
        tick_dtype = np.dtype(TICK_FIELDS + [("p", "f8", (N, 3))])
        self.ticks = Decimator(tick_cap, tick_dtype)
        # exact extrema over ticks
        self.ticks_multi = 0
        self.min_sep = math.inf
        self.max_vel_spread = 0.0
        self.final_vel_spread: float | None = None
        self.final_pos_spread: float | None = None
        self.connected_ticks = 0
        self.strong_all: bool | None = None if not self.directed else True
        self.min_lambda2 = math.inf
        self.max_input_ratio: float | None = None
        #: optional ``on_ticks(rows, V, alive)`` called with every batch of fleet ticks (the tick
        #: rows of TICK_FIELDS + p, velocities (K, N, 3), alive (K, N)), e.g. an MCAP export
        self.on_ticks = None

    # ------------------------------------------------------------------ feeding
    def add(self, tel: Telemetry) -> None:
        """Feed one chunk (arrays sorted by t)."""
        pos = tel.pos[np.isin(tel.pos["vid"], self.vids)] if tel.pos.size else tel.pos
        for v in np.unique(pos["vid"]).tolist() if pos.size else []:
            self.tracks[v].add_pos(pos[pos["vid"] == v])
        if tel.att.size:
            for v in np.unique(tel.att["vid"]).tolist():
                if v in self.tracks:
                    self.tracks[v].att.extend(tel.att[tel.att["vid"] == v])
        if tel.mode.size:
            for v in np.unique(tel.mode["vid"]).tolist():
                if v in self.tracks:
                    self.tracks[v].add_modes(tel.mode[tel.mode["vid"] == v])
        sp = tel.sp
        if sp.size:
            for v in np.unique(sp["vid"]).tolist():
                if v in self.tracks:
                    rows = sp[sp["vid"] == v]
                    self.tracks[v].sp.extend(rows)
                    self.tracks[v].n_setpoints += rows.size
        if pos.size:
            self._ticks(pos, sp)

    def _ticks(self, pos: np.ndarray, sp: np.ndarray) -> None:
        # times relative to t0: absolute tlog times (~1.7e9 s) have only 0.24 µs resolution
        if self.t0 is None:
            self.t0 = float(pos["t"][0])
        t0 = self.t0
        t_hi = float(pos["t"].max()) - t0
        k0 = self.n_ticks
        K = int(math.floor(t_hi / self.tick_dt + 1e-9)) + 1 - k0
        if K <= 0:
            self._carry(pos, sp)
            return
        ticks = (k0 + np.arange(K)) * self.tick_dt  # tick k at k·dt exactly (no accumulation)
        N = self.N
        P = np.full((K, N, 3), np.nan)
        V = np.full((K, N, 3), np.nan)
        A = np.full((K, N, 3), np.nan)
        alive = np.zeros((K, N), bool)
        eps = 1e-6  # tlog timestamps are whole µs: a sample within 1 µs of a tick is at it
        for i, vid in enumerate(self.vids):
            rows = pos[pos["vid"] == vid]
            tt = np.concatenate([[self.last_t[i]], rows["t"] - t0])
            pp = np.concatenate([self.last_p[i][None], rows["p"]])
            vv = np.concatenate([self.last_v[i][None], rows["v"]])
            k = np.searchsorted(tt, ticks + eps, side="right") - 1
            ok = (k >= 0) & (ticks - tt[np.maximum(k, 0)] <= self.stale_s) & np.isfinite(pp[np.maximum(k, 0)]).all(1)
            kk = np.maximum(k, 0)
            age = np.where(ok, ticks - tt[kk], 0.0)[:, None]
            vk = vv[kk]
            # each vehicle is sampled at its own instants: carry its last sample to the tick
            # with its own velocity (first-order hold), so fleet metrics are not aliased
            P[:, i] = pp[kk] + np.where(np.isfinite(vk), vk, 0.0) * age
            V[:, i] = vk
            alive[:, i] = ok
            s = sp[sp["vid"] == vid] if sp.size else sp
            ta = np.concatenate([[self.last_a_t[i]], s["t"] - t0]) if s.size else np.array([self.last_a_t[i]])
            aa = np.concatenate([self.last_a[i][None], s["a"]]) if s.size else self.last_a[i][None]
            ka = np.searchsorted(ta, ticks + eps, side="right") - 1
            oka = (ka >= 0) & (ticks - ta[np.maximum(ka, 0)] <= self.stale_s)
            A[:, i] = np.where(oka[:, None], aa[np.maximum(ka, 0)], np.nan)
        self._carry(pos, sp)
        self._metrics(ticks + t0, P, V, A, alive)
        self.n_ticks += K

    def _carry(self, pos, sp) -> None:
        for i, vid in enumerate(self.vids):
            rows = pos[pos["vid"] == vid]
            if rows.size:
                self.last_t[i], self.last_p[i], self.last_v[i] = rows["t"][-1] - self.t0, rows["p"][-1], rows["v"][-1]
            if sp.size:
                s = sp[sp["vid"] == vid]
                if s.size:
                    self.last_a_t[i], self.last_a[i] = s["t"][-1] - self.t0, s["a"][-1]

    # ------------------------------------------------------------------ metrics
    def _metrics(self, ticks, P, V, A, alive) -> None:
        K, N = alive.shape
        d = self.dim
        out = np.zeros(K, self.ticks.buf.dtype)
        out["t"] = ticks
        out["p"] = P
        out["n_alive"] = alive.sum(1)
        out["min_sep"] = np.nan
        out["vel_spread"] = np.nan
        out["lambda2"] = np.nan
        out["input_ratio"] = np.nan
        # input ratio over vehicles with a commanded acceleration (may be one vehicle)
        if self.bounds is not None:
            un = np.linalg.norm(A[:, :, :d], axis=2) * self.mass[None, :] / self.bounds[None, :]
            un = np.where(alive & np.isfinite(un), un, np.nan)
            has = np.isfinite(un).any(1)
            if has.any():
                r = np.nanmax(np.where(has[:, None], un, 0.0), axis=1)
                out["input_ratio"][has] = r[has]
                self.max_input_ratio = max(self.max_input_ratio or 0.0, float(r[has].max()))
        multi = out["n_alive"] >= 2
        if N >= 2 and multi.any():
            masks = {}
            for k in np.flatnonzero(multi):
                masks.setdefault(alive[k].tobytes(), []).append(k)
            for key, ks in masks.items():
                ks = np.asarray(ks)
                sel = np.frombuffer(key, dtype=bool)
                Pk, Vk = P[ks][:, sel, :d], V[ks][:, sel, :d]
                if sel.sum() <= _BATCH_N_MAX:
                    D = np.linalg.norm(Pk[:, :, None, :] - Pk[:, None, :, :], axis=-1)
                    n = D.shape[1]
                    iu = np.triu_indices(n, 1)
                    out["min_sep"][ks] = D[:, iu[0], iu[1]].min(1)
                    DV = np.linalg.norm(Vk[:, :, None, :] - Vk[:, None, :, :], axis=-1)
                    out["vel_spread"][ks] = DV[:, iu[0], iu[1]].max(1)
                    if self.radius is not None and not self.directed:
                        Aj = (D < float(self.radius.flat[0])) & ~np.eye(n, dtype=bool)
                        L = np.eye(n)[None] * Aj.sum(2)[:, :, None] - Aj
                        lam = np.linalg.eigvalsh(L)[:, 1]
                        out["lambda2"][ks] = lam
                        out["connected"][ks] = lam > 1e-9
                else:
                    for j, k in enumerate(ks):
                        out["min_sep"][k] = metrics.min_pair_distance(Pk[j])
                        out["vel_spread"][k] = metrics.velocity_spread(Vk[j])
                if self.radius is not None and (self.directed or sel.sum() > _BATCH_N_MAX):
                    r = self.radius if self.radius.ndim == 0 else self.radius[sel]
                    for j, k in enumerate(ks):
                        c = metrics.connectivity(Pk[j], r)
                        out["lambda2"][k] = c["lambda2"]
                        out["connected"][k] = c["connected"]
                        if c["strongly_connected"] is not None:
                            self.strong_all = bool(self.strong_all and c["strongly_connected"])
            m = out[multi]
            self.ticks_multi += int(multi.sum())
            self.min_sep = min(self.min_sep, float(np.nanmin(m["min_sep"])))
            self.max_vel_spread = max(self.max_vel_spread, float(np.nanmax(m["vel_spread"])))
            last = np.flatnonzero(multi)[-1]
            self.final_vel_spread = float(out["vel_spread"][last])
            sel = alive[last]
            self.final_pos_spread = metrics.position_spread(P[last][sel][:, :d])
            if self.radius is not None:
                self.connected_ticks += int(m["connected"].sum())
                self.min_lambda2 = min(self.min_lambda2, float(np.nanmin(m["lambda2"])))
        self.ticks.extend(out)
        if self.on_ticks is not None:
            self.on_ticks(out, V, alive)

    # ------------------------------------------------------------------ results
    def fleet_summary(self) -> dict:
        """Fleet metrics with the names of ``fleetctl sim``'s summary (null when not defined)."""
        fin = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
        have_r = self.radius is not None and self.ticks_multi > 0
        return {
            "ticks": int(self.n_ticks),
            "tick_dt_s": self.tick_dt,
            "ticks_with_two_or_more": int(self.ticks_multi),
            "dim": self.dim,
            "radius": None if self.radius is None else (float(self.radius) if self.radius.ndim == 0 else self.radius.tolist()),
            "min_pair_distance": fin(self.min_sep) if self.ticks_multi else None,
            "connected_throughout": (self.connected_ticks == self.ticks_multi) if have_r else None,
            "strongly_connected_throughout": self.strong_all if have_r else None,
            "connected_fraction": (self.connected_ticks / self.ticks_multi) if have_r else None,
            "min_lambda2": fin(self.min_lambda2) if have_r else None,
            "max_velocity_spread": fin(self.max_vel_spread) if self.ticks_multi else None,
            "final_velocity_spread": fin(self.final_vel_spread),
            "final_position_spread": fin(self.final_pos_spread),
            "max_input_ratio": fin(self.max_input_ratio),
        }

    def vehicle_summaries(self, sysid_of=None, t0: float = 0.0) -> list[dict]:
        """The ``vehicles`` list of summary.json, in agent order (mode times relative to t0)."""
        out = []
        for v in self.vids:
            tr = self.tracks[v]
            out.append({
                "sysid": int(sysid_of(v) if sysid_of else v),
                "samples": int(tr.samples),
                "duration_s": float(tr.t_last - tr.t_first) if tr.samples else 0.0,
                "path_length_m": float(tr.path_length),
                "max_speed_m_s": float(tr.max_speed),
                "modes": tr.mode_names(),
                "armed_ever": any(a for _, _, a in tr.modes),
                "mode_changes": [{"t": float(t - t0), "mode": m, "armed": a} for t, m, a in tr.modes[:200]],
                "setpoints_received": int(tr.n_setpoints),
            })
        return out
