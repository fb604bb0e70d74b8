"""The channel set of a fleet (:class:`FleetChannels`) and one fleet sample (:class:`FleetFrame`):
what ``run --foxglove`` publishes live and the MCAP exports write (table in the package docstring)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from fleetctl.link import frames
from fleetctl.link.frames import GeoPoint
from fleetctl.logs.foxglove.common import (
    CONTROL_SCHEMA, FRAME, METRICS_SCHEMA, METRICS_TOPIC, SCENE_TOPIC, _f, _fox, _vec, control_topic,
    heading_quaternions, lambda2, location_topic, pose_topic, unique_edges)


@dataclass
class FleetFrame:
    """One instant of the fleet for :meth:`FleetChannels.fleet`. N agents.

    Attributes:
        t: mission/log time [s]; t_ns: log time [ns].
        p3, v3: (N, 3) ENU [m, m/s] (NaN rows = unknown). alive: (N,) bool.
        edges: (2, E) graph edges in agent indices (dst receives from src) or None.
        u_ratio, u_norm: (N,) ‖u_i‖/û_i and ‖u_i‖ or None. leader_p3: (3,) or None.
        radius: unused by the channels (kept for callers that compute edges from it).
    """

    t: float
    t_ns: int
    p3: np.ndarray
    v3: np.ndarray
    alive: np.ndarray
    edges: np.ndarray | None = None
    u_ratio: np.ndarray | None = None
    u_norm: np.ndarray | None = None
    leader_p3: np.ndarray | None = None
    radius: object = None


class FleetChannels:
    """The channels of one fleet on a Foxglove ``Context`` (a live server's or an MCAP
    writer's). See the module docstring for the topics.

    Args:
        n: number of agents. ref: geodetic origin of the mission frame (None: no location).
        context: a ``foxglove.Context``. labels: (N,) names ("sysid 3"); meta: per agent
            metadata dicts (sysid, link). bounds: (N,) û_i [N] or None.
        min_separation: diameter of the vehicles' spheres [m]. obstacles: an
            :class:`~fleetctl.laws.obstacles.Obstacles` or None. setpoint_kind: velocity |
            acceleration | none.
    """

    def __init__(self, n: int, *, ref: GeoPoint | None, context, labels=None, meta=None, bounds=None,
                 min_separation: float = 0.3, obstacles=None, setpoint_kind: str = "velocity"):
        fox, ch, msg = _fox()
        self._m = msg
        self.n = int(n)
        self.ref = ref
        self.labels = list(labels) if labels is not None else [str(k + 1) for k in range(n)]
        self.bounds = None if bounds is None else np.broadcast_to(np.asarray(bounds, float), (n,))
        self.min_separation = float(min_separation)
        self.obstacles = obstacles
        self.setpoint_kind = setpoint_kind
        meta = meta or [{} for _ in range(n)]
        md = [{"agent": str(k + 1), "label": self.labels[k], **{a: str(b) for a, b in meta[k].items()}}
              for k in range(n)]
        self.loc = [ch.LocationFixChannel(location_topic(k + 1), context=context, metadata=md[k]) for k in range(n)] \
            if ref is not None else None
        self.pose = [ch.PoseInFrameChannel(pose_topic(k + 1), context=context, metadata=md[k]) for k in range(n)]
        cs = fox.Schema(name="fleetctl.VehicleControl", encoding="jsonschema", data=json.dumps(CONTROL_SCHEMA).encode())
        ms = fox.Schema(name="fleetctl.FleetMetrics", encoding="jsonschema", data=json.dumps(METRICS_SCHEMA).encode())
        self.ctl = [fox.Channel(control_topic(k + 1), schema=cs, message_encoding="json", context=context,
                                metadata=md[k]) for k in range(n)]
        self.scene = ch.SceneUpdateChannel(SCENE_TOPIC, context=context)
        self.metrics = fox.Channel(METRICS_TOPIC, schema=ms, message_encoding="json", context=context)
        self.colors = [self._color(k) for k in range(n)]
        self._static_sent = False

    def _color(self, k: int):
        import colorsys

        r, g, b = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.75, 0.95)
        return self._m.Color(r=r, g=g, b=b, a=1.0)

    def _ts(self, t_ns: int):
        t_ns = int(t_ns)
        return self._m.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)

    # ------------------------------------------------------------------ per vehicle
    def positions(self, t_ns, p3, v3, quat=None, which=None, only_subscribed: bool = False) -> None:
        """Location and pose of the agents ``which`` (default all finite rows) at ``t_ns``
        [ns]: ``p3``, ``v3`` (N, 3) ENU [m, m/s]; ``quat`` (N, 4) (x, y, z, w) or None (the
        heading of the velocity)."""
        p3 = np.asarray(p3, float)
        v3 = np.asarray(v3, float)
        ok = np.isfinite(p3).all(1)
        idx = np.flatnonzero(ok) if which is None else np.asarray([i for i in which if ok[i]], dtype=np.int64)
        if only_subscribed:
            idx = np.asarray([i for i in idx.tolist() if self.pose[i].has_sinks()
                              or (self.loc is not None and self.loc[i].has_sinks())], dtype=np.int64)
        if idx.size == 0:
            return
        q = heading_quaternions(v3[idx]) if quat is None else np.asarray(quat, float)[idx]
        self._log(idx, np.full(idx.size, int(t_ns), dtype=np.int64), p3[idx], v3[idx], q)

    def track(self, k: int, t_ns, p3, v3, quat=None) -> None:
        """M samples of agent ``k`` (0-based): ``t_ns`` (M,) [ns], ``p3``, ``v3`` (M, 3) ENU,
        ``quat`` (M, 4) or None (heading of the velocity)."""
        p3 = np.asarray(p3, float)
        ok = np.isfinite(p3).all(1)
        if not ok.any():
            return
        v3 = np.asarray(v3, float)[ok]
        q = heading_quaternions(v3) if quat is None else np.asarray(quat, float)[ok]
        self._log(np.full(int(ok.sum()), k, dtype=np.int64), np.asarray(t_ns, dtype=np.int64)[ok], p3[ok], v3, q)

    def _log(self, idx, tns, p3, v3, q) -> None:
        """Rows j: agent idx[j] at tns[j] with p3[j], v3[j], q[j] (all finite positions)."""
        m = self._m
        vv = np.where(np.isfinite(v3), v3, 0.0)
        if self.loc is not None:
            lat, lon, alt = frames.mission_to_geo(self.ref, p3)
            # heading: clockwise from north, of the body's forward (x) axis
            fwd_e = 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)
            fwd_n = 2 * (q[:, 0] * q[:, 1] + q[:, 2] * q[:, 3])
            heading = np.mod(np.arctan2(fwd_e, fwd_n), 2 * np.pi)
            geo = np.stack([lat, lon, alt, heading], axis=1).tolist()
        P, Q, V, T, I = p3.tolist(), q.tolist(), vv.tolist(), tns.tolist(), idx.tolist()
        for j, i in enumerate(I):
            ts = self._ts(T[j])
            if self.loc is not None:
                la, lo, al, hd = geo[j]
                self.loc[i].log(m.LocationFix(timestamp=ts, frame_id=FRAME, latitude=la, longitude=lo, altitude=al,
                                              heading=hd, velocity=m.Vector3(x=V[j][0], y=V[j][1], z=V[j][2]),
                                              color=self.colors[i]), log_time=T[j])
            x, y, z = P[j]
            qx, qy, qz, qw = Q[j]
            self.pose[i].log(m.PoseInFrame(timestamp=ts, frame_id=FRAME, pose=m.Pose(
                position=m.Vector3(x=x, y=y, z=z), orientation=m.Quaternion(x=qx, y=qy, z=qz, w=qw))), log_time=T[j])

    def control(self, t: float, t_ns, u, setpoint=None, which=None, only_subscribed: bool = False) -> None:
        """The law's inputs ``u`` (N, n) [N] (NaN rows: none) and the setpoints sent (N, n) or
        None, lifted to ENU 3-vectors, for the agents ``which`` (default: finite rows)."""
        u = np.asarray(u, float)
        u3 = np.zeros((u.shape[0], 3))
        u3[:, : u.shape[1]] = u
        ok = np.isfinite(u3).all(1)
        idx = np.flatnonzero(ok) if which is None else [i for i in which if ok[i]]
        sp3 = None
        if setpoint is not None:
            sp = np.asarray(setpoint, float)
            sp3 = np.zeros((sp.shape[0], 3))
            sp3[:, : sp.shape[1]] = sp
        un = np.linalg.norm(u3, axis=1)
        tns = np.broadcast_to(np.asarray(t_ns, dtype=np.int64), (u.shape[0],))
        tt = np.broadcast_to(np.asarray(t, float), (u.shape[0],))
        for i in np.asarray(idx, dtype=np.int64).tolist():
            c = self.ctl[i]
            if only_subscribed and not c.has_sinks():
                continue
            b = None if self.bounds is None else float(self.bounds[i])
            c.log({"t": _f(tt[i]), "u": _vec(u3[i]), "u_norm": _f(un[i]), "u_bound": b,
                   "u_ratio": None if not b else _f(un[i] / b),
                   "setpoint": None if sp3 is None else _vec(sp3[i]),
                   "setpoint_kind": self.setpoint_kind}, log_time=int(tns[i]))

    # ------------------------------------------------------------------ fleet
    def fleet(self, fr: FleetFrame, only_subscribed: bool = False) -> None:
        """The scene (graph edges, vehicles, leader, obstacles) and the fleet metrics."""
        if not only_subscribed or self.scene.has_sinks():
            self.scene.log(self._scene(fr), log_time=int(fr.t_ns))
        if not only_subscribed or self.metrics.has_sinks():
            self.metrics.log(self._metrics(fr), log_time=int(fr.t_ns))

    def _scene(self, fr: FleetFrame):
        m = self._m
        ts = self._ts(fr.t_ns)
        p3, v3 = np.asarray(fr.p3, float), np.asarray(fr.v3, float)
        ok = np.asarray(fr.alive, bool) & np.isfinite(p3).all(1)
        ident = m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        origin = m.Pose(position=m.Vector3(x=0.0, y=0.0, z=0.0), orientation=ident)
        P = p3.tolist()
        lines = []
        e = unique_edges(fr.edges, self.n)
        if e.shape[1]:
            keep = ok[e[0]] & ok[e[1]]
            pts = []
            for a, b in zip(e[0][keep].tolist(), e[1][keep].tolist()):
                pts.append(m.Point3(x=P[a][0], y=P[a][1], z=P[a][2]))
                pts.append(m.Point3(x=P[b][0], y=P[b][1], z=P[b][2]))
            if pts:
                lines.append(m.LinePrimitive(type=m.LinePrimitiveLineType.LineList, pose=origin, thickness=2.0,
                                             scale_invariant=True, points=pts,
                                             color=m.Color(r=0.6, g=0.6, b=0.6, a=0.9)))
        vv = np.where(np.isfinite(v3), v3, 0.0).tolist()
        vel_pts, vel_cols, spheres, texts = [], [], [], []
        d = self.min_separation
        for i in np.flatnonzero(ok).tolist():
            x, y, z = P[i]
            pos = m.Pose(position=m.Vector3(x=x, y=y, z=z), orientation=ident)
            spheres.append(m.SpherePrimitive(pose=pos, size=m.Vector3(x=d, y=d, z=d), color=self.colors[i]))
            texts.append(m.TextPrimitive(pose=m.Pose(position=m.Vector3(x=x, y=y, z=z + max(d, 0.3)), orientation=ident),
                                         billboard=True, font_size=14.0, scale_invariant=True,
                                         color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0), text=self.labels[i]))
            vel_pts += [m.Point3(x=x, y=y, z=z), m.Point3(x=x + vv[i][0], y=y + vv[i][1], z=z + vv[i][2])]
            vel_cols += [self.colors[i], self.colors[i]]
        if vel_pts:
            lines.append(m.LinePrimitive(type=m.LinePrimitiveLineType.LineList, pose=origin, thickness=3.0,
                                         scale_invariant=True, points=vel_pts, colors=vel_cols))
        ents = [m.SceneEntity(timestamp=ts, frame_id=FRAME, id="fleet", lines=lines, spheres=spheres, texts=texts)]
        if fr.leader_p3 is not None and np.isfinite(fr.leader_p3).all():
            lx, ly, lz = (float(c) for c in fr.leader_p3)
            ents.append(m.SceneEntity(timestamp=ts, frame_id=FRAME, id="leader", spheres=[m.SpherePrimitive(
                pose=m.Pose(position=m.Vector3(x=lx, y=ly, z=lz), orientation=ident), size=m.Vector3(x=0.5, y=0.5, z=0.5),
                color=m.Color(r=0.1, g=0.1, b=0.1, a=1.0))], texts=[m.TextPrimitive(
                pose=m.Pose(position=m.Vector3(x=lx, y=ly, z=lz + 0.6), orientation=ident), billboard=True,
                font_size=14.0, scale_invariant=True, color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0), text="leader")]))
        if not self._static_sent and self.obstacles is not None:
            ents.append(self._obstacles(ts))
        self._static_sent = True
        return m.SceneUpdate(entities=ents)

    def _obstacles(self, ts):
        m = self._m
        ident = m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        grey = m.Color(r=0.45, g=0.45, b=0.45, a=0.6)
        spheres, cubes = [], []
        for s in self.obstacles.spheres:
            c = np.zeros(3)
            c[: len(s.center)] = s.center
            dia = 2 * float(s.radius)
            # a 2-D mission's spheres are discs in the plane: tall cylinders read better, but a
            # sphere at the flight plane is what the law sees
            spheres.append(m.SpherePrimitive(pose=m.Pose(position=m.Vector3(x=float(c[0]), y=float(c[1]), z=float(c[2])),
                                                         orientation=ident), size=m.Vector3(x=dia, y=dia, z=dia), color=grey))
        for w in self.obstacles.walls:
            pt = np.zeros(3)
            pt[: len(w.point)] = w.point
            nrm = np.zeros(3)
            nrm[: len(w.normal)] = w.normal
            yaw = math.atan2(nrm[1], nrm[0])
            q = frames.quaternion_yaw_enu(yaw)
            cubes.append(m.CubePrimitive(pose=m.Pose(position=m.Vector3(x=float(pt[0]), y=float(pt[1]), z=float(pt[2])),
                                                     orientation=m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])),
                                         size=m.Vector3(x=0.05, y=200.0, z=20.0), color=grey))
        # lifetime 0: the obstacles stay until replaced
        return m.SceneEntity(timestamp=ts, frame_id=FRAME, id="obstacles", spheres=spheres, cubes=cubes)

    def _metrics(self, fr: FleetFrame) -> dict:
        from fleetctl import metrics

        p3, v3 = np.asarray(fr.p3, float), np.asarray(fr.v3, float)
        ok = np.asarray(fr.alive, bool) & np.isfinite(p3).all(1)
        n_alive = int(ok.sum())
        min_sep = lam = conn = vs = None
        if n_alive >= 2:
            min_sep = _f(metrics.min_pair_distance(p3[ok]))
            vv = v3[ok]
            vv = vv[np.isfinite(vv).all(1)]
            vs = _f(metrics.velocity_spread(vv)) if len(vv) >= 2 else None
        e = unique_edges(fr.edges, self.n)
        n_edges = int(e.shape[1])
        if fr.edges is not None and 2 <= n_alive <= 300:
            lam = _f(lambda2(e, ok))
            conn = None if lam is None else lam > 1e-9
        ur = None if fr.u_ratio is None else np.asarray(fr.u_ratio, float)
        un = None if fr.u_norm is None else np.asarray(fr.u_norm, float)
        speed = np.linalg.norm(v3, axis=1)
        veh = [{"label": self.labels[i], "u_ratio": None if ur is None else _f(ur[i]),
                "u_norm": None if un is None else _f(un[i]), "speed": _f(speed[i])} for i in np.flatnonzero(ok).tolist()]
        mx = None
        if ur is not None and np.isfinite(ur[ok]).any():
            mx = _f(np.nanmax(ur[ok]))
        return {"t": _f(fr.t), "n_alive": n_alive, "n_edges": n_edges, "min_separation": min_sep, "lambda2": lam,
                "connected": conn, "velocity_spread": vs, "max_u_ratio": mx, "vehicles": veh}
