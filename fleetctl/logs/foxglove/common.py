"""What every Foxglove module shares: the SDK import (:func:`_fox`), topics, JSON schemas,
the default map origin, and the fleet geometry the channels draw (edges, λ2, headings)."""

from __future__ import annotations

import math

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
