"""Foxglove channels of a fleet: one mapping from fleetctl's data to Foxglove's schemas.

The same channels are written live by ``fleetctl run --foxglove`` (WebSocket server,
:mod:`fleetctl.runtime.foxglove_live`) and to MCAP files by ``fleetctl replay LOG --export
FILE.mcap`` and ``fleetctl sim MISSION --export FILE.mcap`` (:func:`export_replay`,
:func:`export_sim`), so the layout ``docs/foxglove/fleetctl.json`` opens any of them.

Channels (agent k = 1..N in mission order; frame ``mission`` = the mission frame, ENU, metres):

===============================  =====================  ========================================
topic                            schema                 content
===============================  =====================  ========================================
``/vehicle/{k}/location``        foxglove.LocationFix   latitude, longitude, altitude [m AMSL]
                                                        from the mission ENU position and the
                                                        mission frame's geodetic origin
                                                        (:func:`fleetctl.link.frames.mission_to_geo`),
                                                        velocity (ENU m/s), heading
``/vehicle/{k}/pose``            foxglove.PoseInFrame   position (ENU) and orientation (the
                                                        vehicle's attitude when logged, else the
                                                        heading of its velocity)
``/vehicle/{k}/control``         JSON                   ``u`` (the law's input, ENU 3-vector
                                                        [N]), ``u_norm``, ``u_bound`` (û_i),
                                                        ``u_ratio``, ``setpoint`` (what was sent:
                                                        velocity [m/s] or acceleration [m/s²],
                                                        ENU), ``setpoint_kind``
``/fleet/scene``                 foxglove.SceneUpdate   the proximity graph's edges (lines), each
                                                        vehicle (sphere of diameter
                                                        ``min_separation``, label, velocity
                                                        arrow over 1 s), the leader, obstacles
``/fleet/metrics``               JSON                   ``n_alive``, ``n_edges``,
                                                        ``min_separation`` (3-D [m]), ``lambda2``,
                                                        ``connected``, ``velocity_spread``,
                                                        ``max_u_ratio``, and ``vehicles``:
                                                        ``[{label, u_ratio, u_norm, speed}]`` (one
                                                        plot series per vehicle)
===============================  =====================  ========================================

Channel metadata: ``agent`` (k), ``sysid`` and ``link`` when known. Message times
(``log_time`` and the messages' ``timestamp``) are nanoseconds: wall time for ``run``, the
log's times for ``replay`` (epoch seconds for tlogs), mission time from 0 for ``sim``.

``foxglove-sdk`` is imported when a channel set is built (a missing or broken install is one
line, :class:`~fleetctl.errors.FleetctlError`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleetctl.errors import FleetctlError
from fleetctl.link import frames
from fleetctl.link.frames import GeoPoint

#: PX4 SITL's default home (also the bundled mock's): where ``sim --export`` places the mission
#: frame on the map unless ``--origin`` is given
DEFAULT_ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)
FRAME = "mission"

CONTROL_SCHEMA = {
    "type": "object", "title": "fleetctl.VehicleControl",
    "properties": {
        "t": {"type": "number", "description": "mission time [s]"},
        "u": {"type": "array", "items": {"type": "number"}, "description": "law input u_i, ENU [N]"},
        "u_norm": {"type": "number"}, "u_bound": {"type": ["number", "null"]}, "u_ratio": {"type": ["number", "null"]},
        "setpoint": {"type": ["array", "null"], "items": {"type": "number"}, "description": "setpoint sent, ENU"},
        "setpoint_kind": {"type": "string"},
    },
}
METRICS_SCHEMA = {
    "type": "object", "title": "fleetctl.FleetMetrics",
    "properties": {
        "t": {"type": "number"}, "n_alive": {"type": "integer"}, "n_edges": {"type": "integer"},
        "min_separation": {"type": ["number", "null"]}, "lambda2": {"type": ["number", "null"]},
        "connected": {"type": ["boolean", "null"]}, "velocity_spread": {"type": ["number", "null"]},
        "max_u_ratio": {"type": ["number", "null"]},
        "vehicles": {"type": "array", "items": {"type": "object", "properties": {
            "label": {"type": "string"}, "u_ratio": {"type": ["number", "null"]},
            "u_norm": {"type": ["number", "null"]}, "speed": {"type": ["number", "null"]}}}},
    },
}


def _fox():
    try:
        import foxglove
        from foxglove import channels, messages
    except Exception as e:  # ImportError, or a broken native module
        raise FleetctlError(f"Foxglove output needs the foxglove-sdk package (pip install foxglove-sdk): "
                            f"{type(e).__name__}: {e}") from None
    return foxglove, channels, messages


def location_topic(k: int) -> str:
    return f"/vehicle/{k}/location"


def pose_topic(k: int) -> str:
    return f"/vehicle/{k}/pose"


def control_topic(k: int) -> str:
    return f"/vehicle/{k}/control"


SCENE_TOPIC = "/fleet/scene"
METRICS_TOPIC = "/fleet/metrics"


def _f(x):
    """A JSON number, or None for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def _vec(x) -> list:
    return [_f(c) for c in x]


def heading_quaternions(v3: np.ndarray) -> np.ndarray:
    """(N, 4) orientation along each horizontal velocity (identity where it is below 5 cm/s)."""
    v3 = np.asarray(v3, float)
    yaw = np.arctan2(v3[:, 1], v3[:, 0])
    q = frames.quaternion_yaw_enu(np.where(np.isfinite(yaw), yaw, 0.0))
    slow = ~(np.hypot(v3[:, 0], v3[:, 1]) > 0.05)
    q[slow] = (0.0, 0.0, 0.0, 1.0)
    return q


def unique_edges(edges, n: int) -> np.ndarray:
    """(2, E) edges (src, dst) -> (2, E') with each undirected pair once (i < j)."""
    if edges is None or np.size(edges) == 0:
        return np.zeros((2, 0), dtype=np.int64)
    e = np.asarray(edges, dtype=np.int64)
    a, b = np.minimum(e[0], e[1]), np.maximum(e[0], e[1])
    key = np.unique(a * n + b)
    return np.stack([key // n, key % n])


def proximity_edges(p: np.ndarray, radius, alive=None) -> np.ndarray:
    """(2, E) proximity edges (dst receives from src) among the ``alive`` agents of p (N, n)
    for radius r or r_i [m], in agent indices; empty without a radius."""
    from fleetctl.graph.neighbours import proximity_neighbours

    if radius is None:
        return np.zeros((2, 0), dtype=np.int64)
    p = np.asarray(p, float)
    idx = np.arange(p.shape[0]) if alive is None else np.flatnonzero(alive & np.isfinite(p).all(1))
    if idx.size < 2:
        return np.zeros((2, 0), dtype=np.int64)
    r = np.asarray(radius, float)
    nb = proximity_neighbours(p[idx], r if r.ndim == 0 else r[idx])
    return np.stack([idx[nb.src], idx[nb.dst]])


def lambda2(edges: np.ndarray, alive: np.ndarray) -> float:
    """Algebraic connectivity λ2 of the undirected graph of ``edges`` (2, E) (each pair once)
    over the ``alive`` agents (N,) (edges to others ignored); 0 when disconnected."""
    idx = np.flatnonzero(alive)
    n = idx.size
    if n < 2:
        return float("nan")
    pos = np.full(alive.shape[0], -1)
    pos[idx] = np.arange(n)
    a, b = pos[edges[0]], pos[edges[1]]
    keep = (a >= 0) & (b >= 0)
    a, b = a[keep], b[keep]
    L = np.zeros((n, n))
    np.add.at(L, (a, b), -1.0)
    np.add.at(L, (b, a), -1.0)
    L[np.arange(n), np.arange(n)] = -L.sum(1)
    return float(max(np.linalg.eigvalsh(L)[1], 0.0))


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


# ---------------------------------------------------------------------- MCAP files
class McapExport:
    """An MCAP file written through the SDK (its own ``Context``, zstd chunks). Use as a
    context manager; :attr:`channels` is built by :meth:`start`."""

    def __init__(self, path):
        self.path = Path(path)
        self.writer = None
        self.ctx = None
        self.channels: FleetChannels | None = None

    def start(self, n: int, **kw) -> FleetChannels:
        fox, _, _ = _fox()
        if self.path.suffix.lower() != ".mcap":
            raise FleetctlError(f"--export {self.path}: the file name must end in .mcap")
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.ctx = fox.Context()
        try:
            self.writer = fox.open_mcap(str(self.path), allow_overwrite=True, context=self.ctx)
        except Exception as e:
            raise FleetctlError(f"--export {self.path}: cannot write: {e}") from None
        self.channels = FleetChannels(n, context=self.ctx, **kw)
        return self.channels

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def export_sim(result, path, *, origin: GeoPoint | None = None, max_frames: int = 20000) -> dict:
    """Write a :class:`~fleetctl.sim.SimResult` to MCAP (the channels of the module docstring).

    Positions are the simulation's (lifted to 3-D at the mission's ``flight.altitude`` for 1-D
    and 2-D missions), placed on the map at ``origin`` (default :data:`DEFAULT_ORIGIN`); the
    graph's edges are the law's topology replayed along the recorded samples (exact when every
    step is recorded); ``setpoint`` is none (the ideal model has no setpoints). Times: mission
    time from 0. Returns ``{"path", "frames", "messages"}``."""
    from fleetctl.laws import build_controller
    from fleetctl.state import FleetState

    mission = result.mission
    T, N, n = result.p.shape
    z = float(mission.model.flight.altitude) if n < 3 else 0.0
    stride = max(1, int(math.ceil(T / max_frames)))
    ks = list(range(0, T, stride))
    if ks[-1] != T - 1:
        ks.append(T - 1)
    ctrl = build_controller(mission)
    bounds = None if mission.input_bound is None else np.asarray(mission.input_bound, float)
    fl = mission.model.flight
    with McapExport(path) as ex:
        ch = ex.start(N, ref=origin or DEFAULT_ORIGIN, labels=[f"agent {k + 1}" for k in range(N)], bounds=bounds,
                      min_separation=float(fl.min_separation), obstacles=ctrl.obstacles or None, setpoint_kind="none")
        topo = None
        alive = np.ones(N, bool)
        msgs = 0
        for k in ks:
            t = float(result.t[k])
            t_ns = int(round(t * 1e9))
            st = FleetState(t, result.p[k], result.v[k])
            topo = ctrl.init_topology(st) if topo is None else ctrl.update_topology(topo, st)
            p3 = frames.lift(result.p[k], n, z)
            v3 = frames.lift(result.v[k], n, 0.0)
            ch.positions(t_ns, p3, v3)
            ch.control(t, t_ns, result.u[k])
            un = np.linalg.norm(result.u[k], axis=1)
            lp = None if result.leader_p is None else frames.lift(result.leader_p[k][None], n, z)[0]
            ch.fleet(FleetFrame(t=t, t_ns=t_ns, p3=p3, v3=v3, alive=alive,
                                edges=np.stack([topo.neighbours.src, topo.neighbours.dst]),
                                u_ratio=None if bounds is None else un / bounds, u_norm=un, leader_p3=lp,
                                radius=np.asarray(ctrl.radius, float)))
            msgs += 3 * N + 2
    return {"path": str(path), "frames": len(ks), "messages": msgs}


class ReplayExport:
    """``fleetctl replay --export``: positions at every logged sample, controls at every
    logged setpoint (or record tick), the scene and metrics at every fleet tick.

    Fed by :func:`fleetctl.logs.replay.replay` with telemetry chunks (:meth:`add`) and the
    accumulator's ticks (:meth:`ticks`). ``vids``: the vehicles in agent order; ``mass``,
    ``bounds``: (N,) or None; ``radius``: for the graph's edges and λ2 (None: no edges).
    """

    def __init__(self, path, vids, *, ref: GeoPoint | None, labels, meta, mass=None, bounds=None, radius=None,
                 min_separation: float = 0.3, obstacles=None, setpoint_kind: str = "velocity"):
        self.vids = list(vids)
        self.index = {v: k for k, v in enumerate(self.vids)}
        self.n = len(self.vids)
        self.mass = np.ones(self.n) if mass is None else np.broadcast_to(np.asarray(mass, float), (self.n,))
        self.radius = radius
        self.ex = McapExport(path)
        self.ch = self.ex.start(self.n, ref=ref, labels=labels, meta=meta, bounds=bounds,
                                min_separation=min_separation, obstacles=obstacles, setpoint_kind=setpoint_kind)
        self.att_t = {v: np.empty(0) for v in self.vids}
        self.att_q = {v: np.empty((0, 4)) for v in self.vids}
        self.positions_written = 0
        self.frames = 0

    def add(self, tel) -> None:
        """One telemetry chunk: every position sample (location + pose, with the attitude of
        the latest ATTITUDE before it) and every setpoint (control)."""
        if tel.att.size:
            for v in np.unique(tel.att["vid"]).tolist():
                if v in self.index:
                    a = tel.att[tel.att["vid"] == v]
                    q = frames.quaternion_frd_ned_to_flu_enu(a["rpy"][:, 0], a["rpy"][:, 1], a["rpy"][:, 2])
                    # keep the last one for the next chunk
                    self.att_t[v] = np.concatenate([self.att_t[v][-1:], a["t"]])
                    self.att_q[v] = np.concatenate([self.att_q[v][-1:], q])
        pos = tel.pos
        for v in (np.unique(pos["vid"]).tolist() if pos.size else []):
            k = self.index.get(v)
            if k is None:
                continue
            rows = pos[pos["vid"] == v]
            q = None
            if self.att_t[v].size:
                j = np.searchsorted(self.att_t[v], rows["t"], side="right") - 1
                if (j >= 0).all():
                    q = self.att_q[v][j]
            self.ch.track(k, np.round(rows["t"] * 1e9).astype(np.int64), rows["p"], rows["v"], q)
            self.positions_written += int(np.isfinite(rows["p"]).all(1).sum())
        sp = tel.sp
        for v in (np.unique(sp["vid"]).tolist() if sp.size else []):
            k = self.index.get(v)
            if k is None:
                continue
            rows = sp[sp["vid"] == v]
            for s in range(rows.size):
                a = rows["a"][s]
                u = np.full((self.n, 3), np.nan)
                u[k] = np.where(np.isfinite(a), a, 0.0) * self.mass[k]
                setp = np.full((self.n, 3), np.nan)
                vs = rows["v"][s]
                setp[k] = vs if np.isfinite(vs).any() else a
                self.ch.control(float(rows["t"][s]), int(round(rows["t"][s] * 1e9)), u, setp, which=[k])

    def ticks(self, rows, V, alive) -> None:
        """Fleet ticks: the accumulator's rows (t [s], p (N, 3) ...), velocities V (K, N, 3),
        ``alive`` (K, N); the edges are the proximity graph for :attr:`radius`."""
        for j in range(rows.size):
            p3 = rows["p"][j]
            al = alive[j]
            self.ch.fleet(FleetFrame(t=float(rows["t"][j]), t_ns=int(round(rows["t"][j] * 1e9)), p3=p3,
                                     v3=V[j], alive=al, edges=proximity_edges(p3, self.radius, al)))
            self.frames += 1

    def close(self) -> dict:
        self.ex.close()
        return {"path": str(self.ex.path), "positions": self.positions_written, "frames": self.frames}


# ---------------------------------------------------------------------- layout
def layout(n_vehicles: int = 10) -> dict:
    """The Foxglove layout of these channels (``docs/foxglove/fleetctl.json`` is
    ``layout(10)``): a map of every ``/vehicle/*/location``, the 3-D scene in the mission
    frame, fleet plots (min separation, λ2, ‖u_i‖/û_i per vehicle from ``/fleet/metrics``),
    per-vehicle input norms against their bounds for the first ``n_vehicles``, and the raw
    metrics."""
    import foxglove.layouts as fl

    k = max(1, int(n_vehicles))
    def series(value, label, **kw):
        return fl.PlotSeries(value=value, label=label, enabled=True, timestamp_method="receiveTime", **kw)

    ctl = [series(f"{control_topic(i)}.u_norm", f"‖u‖ {i}") for i in range(1, k + 1)]
    ctl += [series(f"{control_topic(i)}.u_bound", f"û {i}", line_style="dashed") for i in range(1, k + 1)]
    scene = fl.ThreeDeePanel(title="fleet (mission frame, ENU)", config=fl.ThreeDeeConfig(
        follow_tf=FRAME, fixed_frame=FRAME,
        topics={SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                **{pose_topic(i): fl.BaseRendererPoseTopicSettings(visible=True) for i in range(1, k + 1)}},
        camera_state=fl.ThreeDeeCameraState(distance=40.0, perspective=True, phi=45.0, theta_offset=45.0)))
    mp = fl.MapPanel(title="fleet on the map", config=fl.MapConfig(layer="map", zoom_level=19.0))
    fleet_plot = fl.PlotPanel(title="separation and connectivity", config=fl.PlotConfig(paths=[
        series(f"{METRICS_TOPIC}.min_separation", "min separation [m]"),
        series(f"{METRICS_TOPIC}.lambda2", "λ2"),
        series(f"{METRICS_TOPIC}.velocity_spread", "velocity spread [m/s]"),
    ], show_legend=True))
    ratio_plot = fl.PlotPanel(title="‖u_i‖ / û_i per vehicle (bound = 1)", config=fl.PlotConfig(paths=[
        series(f"{METRICS_TOPIC}.vehicles", "u_ratio", dynamic_label_field="label", dynamic_value_field="u_ratio"),
    ], show_legend=True, max_y_value=1.2, min_y_value=0.0))
    inputs_plot = fl.PlotPanel(title="input norms and bounds [N]", config=fl.PlotConfig(paths=ctl, show_legend=True))
    raw = fl.RawMessagesPanel(title="fleet metrics", config=fl.RawMessagesConfig(topic_path=METRICS_TOPIC))
    lay = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=mp)])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=fleet_plot), fl.SplitItem(proportion=1, content=ratio_plot),
            fl.SplitItem(proportion=1, content=inputs_plot), fl.SplitItem(proportion=1, content=raw)])),
    ]))
    return exported_layout(json.loads(lay.to_json()))


#: the SDK's panel types -> the panel ids of layouts the Foxglove app exports (and imports)
_PANEL_IDS = {"ThreeDee": "3D", "Map": "map", "Plot": "Plot", "RawMessages": "RawMessages"}


def exported_layout(sdk: dict) -> dict:
    """A layout built with ``foxglove.layouts`` (``{"version", "content"}``) in the form the
    Foxglove app exports and imports from a file (Layouts > Import from file...):
    ``configById`` (panel id -> config, title as ``foxglovePanelTitle``) and ``layout``, a
    binary split tree (``first``, ``second``, ``direction``, ``splitPercentage``)."""
    config: dict = {}

    def node(c):
        if c["type"] == "panel":
            pid = f"{_PANEL_IDS.get(c['panelType'], c['panelType'])}!fleetctl{len(config) + 1}"
            cfg = dict(c.get("config") or {})
            if c.get("title"):
                cfg["foxglovePanelTitle"] = c["title"]
            config[pid] = cfg
            return pid
        items = c["items"]
        if len(items) == 1:
            return node(items[0]["content"])
        first = node(items[0]["content"])
        rest = node({"type": "split", "direction": c["direction"], "items": items[1:]})
        total = sum(float(it.get("proportion", 1)) for it in items)
        return {"first": first, "second": rest, "direction": c["direction"],
                "splitPercentage": round(100.0 * float(items[0].get("proportion", 1)) / total, 4)}

    tree = node(sdk["content"])
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
            "layout": tree}
