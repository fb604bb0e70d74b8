"""Load, validate and override missions.

``load_mission(path)`` parses YAML (never executes anything), validates it against
:class:`~fleetctl.mission.schema.MissionModel` and then checks meaning (sizes match N and dim,
ε < r, ids exist, ...). Every failure is a :class:`~fleetctl.errors.MissionError` naming the
file, the field path and the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import ValidationError

from fleetctl.errors import MissionError
from fleetctl.mission.lawspec import LAW_GAINS, LAWS_NEED_FIXED_GRAPH, LAWS_WITH_HYSTERESIS
from fleetctl.mission import sampling
from fleetctl.mission.schema import Box, MissionModel
from fleetctl.state import FleetState


def _path(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _first_error(err: ValidationError) -> tuple[str, str]:
    # of the alternatives of a union the deepest location is the most specific reason
    errs = err.errors()
    first_field = errs[0]["loc"][:1]
    same = [e for e in errs if e["loc"][:1] == first_field]
    e = max(same, key=lambda e: len(e["loc"]))
    loc = [p for p in e["loc"] if not (isinstance(p, str) and (p.startswith("function-") or p in (
        "Box", "list[list[float]]", "none", "constant", "turn", "sinusoid", "waypoints",
        "float", "list[float]", "bool", "list[str]", "str", "int", "tagged-union[AccelNone,AccelConstant,AccelTurn,AccelSinusoid,AccelWaypoints]")))]
    msg = e["msg"]
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    elif e["type"] == "missing":
        msg = "required field is missing"
    return _path(loc), msg


@dataclass(frozen=True)
class Mission:
    """A validated mission: the parsed model plus per-agent arrays resolved to shape (N,).

    Attributes:
        model: the validated :class:`MissionModel` (field access as in the file).
        source: path of the file (or "<dict>").
        mass: (N,) m_i [kg].
        input_bound: (N,) û_i or None.
        radius: (N,) r_i [m].
        directed_sensing: True when radii differ (proximity digraph).
    """

    model: MissionModel
    source: str
    mass: np.ndarray
    input_bound: np.ndarray | None
    radius: np.ndarray
    directed_sensing: bool

    # convenient pass-throughs
    def __getattr__(self, name: str) -> Any:
        # only called for names not found normally; never recurse while unpickling (no model yet)
        if name.startswith("__") or name == "model":
            raise AttributeError(name)
        return getattr(self.model, name)

    @property
    def n_agents(self) -> int:
        return self.model.agents.count

    def gain(self, name: str):
        """Gain value with the law's default (see :mod:`fleetctl.mission.lawspec`)."""
        g = self.model.gains
        if name in g:
            return g[name]
        return LAW_GAINS[self.model.law][name]

    @property
    def initial_is_random(self) -> bool:
        """True when initial positions or velocities are drawn from a box."""
        return sampling.is_random(self)

    def draw_state(self, rng: np.random.Generator) -> FleetState:
        """One initial state drawn with ``rng``, without resampling
        (:func:`fleetctl.mission.sampling.one_draw`): t = 0, p, v (N, n) [m, m/s], a zeros."""
        return sampling.one_draw(self, rng)

    def to_dict(self) -> dict:
        return self.model.model_dump(mode="json", exclude_none=True)

    def with_overrides(self, overrides: dict[str, Any]) -> "Mission":
        """Validated copy with dotted-path overrides, e.g. ``{"agents.count": 20, "gains.c": 2}``.

        Per-agent lists of the wrong length after a change of ``agents.count`` are an error,
        except scalars, which broadcast. Unknown paths raise MissionError.
        """
        data = self.model.model_dump(mode="python", exclude_none=True)
        for dotted, value in overrides.items():
            keys = dotted.split(".")
            node = data
            for k in keys[:-1]:
                if k not in node or not isinstance(node[k], dict):
                    if k in MissionModel.model_fields or isinstance(node, dict):
                        node = node.setdefault(k, {})
                        continue
                    raise MissionError("unknown parameter path", file=self.source, field=dotted)
                node = node[k]
            node[keys[-1]] = value
        return mission_from_dict(data, source=self.source)


def _per_agent(value, n: int, field: str, source: str, positive: bool = True) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise MissionError(f"has {arr.size} entries but agents.count is {n}", file=source, field=field)
    if positive and not np.all(arr > 0):
        k = int(np.argmin(arr > 0))
        raise MissionError(f"must be > 0 (agent {k + 1} has {arr[k]:g})", file=source, field=field)
    if not np.all(np.isfinite(arr)):
        raise MissionError("must be finite", file=source, field=field)
    return arr


def _check_vec(v, dim: int, field: str, source: str):
    if v is not None and len(v) != dim:
        raise MissionError(f"has {len(v)} components but dim is {dim}", file=source, field=field)


def mission_from_dict(data: dict, source: str = "<dict>") -> Mission:
    """Validate a mission given as a dict (as parsed from YAML)."""
    if not isinstance(data, dict):
        raise MissionError("a mission must be a mapping of fields", file=source)
    try:
        m = MissionModel.model_validate(data)
    except ValidationError as err:
        field, msg = _first_error(err)
        raise MissionError(msg, file=source, field=field or None) from None
    n, dim = m.agents.count, m.dim
    mass = _per_agent(m.agents.mass, n, "agents.mass", source)
    ub = None if m.agents.input_bound is None else _per_agent(m.agents.input_bound, n, "agents.input_bound", source)
    radius = _per_agent(m.agents.sensing_radius, n, "agents.sensing_radius", source)
    if isinstance(m.agents.kind, list) and len(m.agents.kind) != n:
        raise MissionError(f"has {len(m.agents.kind)} entries but agents.count is {n}", file=source, field="agents.kind")
    for key in ("position", "velocity"):
        val = getattr(m.agents.initial, key)
        field = f"agents.initial.{key}"
        if isinstance(val, Box):
            if len(val.box) != dim:
                raise MissionError(f"box has {len(val.box)} ranges but dim is {dim}", file=source, field=field)
        elif val is not None:
            arr = np.asarray(val, dtype=float) if all(len(r) == len(val[0]) for r in val) else None
            if arr is None or arr.shape != (n, dim):
                got = "ragged rows" if arr is None else f"shape {arr.shape}"
                raise MissionError(f"must be {n} rows of {dim} numbers, got {got}", file=source, field=field)
    unknown = set(m.gains) - set(LAW_GAINS[m.law])
    if unknown:
        k = sorted(unknown)[0]
        raise MissionError(f"unknown gain for law {m.law} (known: {', '.join(LAW_GAINS[m.law])})", file=source, field=f"gains.{k}")
    for k, g in m.gains.items():
        arr = np.asarray(g, dtype=float)
        if not np.all(arr > 0) or not np.all(np.isfinite(arr)):
            raise MissionError("gains must be finite and > 0", file=source, field=f"gains.{k}")
    if m.law in LAWS_NEED_FIXED_GRAPH:
        if m.graph is None or not m.graph.edges:
            raise MissionError(f"law {m.law} needs graph.edges", file=source, field="graph.edges")
    if m.graph is not None and m.graph.edges:
        for k, (j, i) in enumerate(m.graph.edges):
            for who in (j, i):
                if not 1 <= who <= n:
                    raise MissionError(f"names agent {who}, but agents are 1..{n}", file=source, field=f"graph.edges[{k}]")
            if i == j:
                raise MissionError("a self-loop is not an edge", file=source, field=f"graph.edges[{k}]")
        if m.graph.weights is not None:
            if len(m.graph.weights) != len(m.graph.edges):
                raise MissionError(f"has {len(m.graph.weights)} entries for {len(m.graph.edges)} edges", file=source, field="graph.weights")
            if not all(w > 0 for w in m.graph.weights):
                raise MissionError("weights must be > 0", file=source, field="graph.weights")
    if m.hysteresis is not None:
        if m.law not in LAWS_WITH_HYSTERESIS:
            raise MissionError(f"law {m.law} has no hysteresis", file=source, field="hysteresis")
        if m.hysteresis >= radius.min():
            raise MissionError(f"ε = {m.hysteresis:g} must be below the sensing radius r = {radius.min():g}", file=source, field="hysteresis")
    if m.offsets is not None:
        arr = np.asarray(m.offsets, dtype=float) if all(len(r) == dim for r in m.offsets) else None
        if arr is None or arr.shape != (n, dim):
            raise MissionError(f"must be {n} rows of {dim} numbers", file=source, field="offsets")
    if m.leader is not None:
        L = m.leader
        _check_vec(L.position, dim, "leader.position", source)
        _check_vec(L.velocity, dim, "leader.velocity", source)
        if not L.informed:
            raise MissionError("at least one agent must be informed", file=source, field="leader.informed")
        for k, a in enumerate(L.informed):
            if not 1 <= a <= n:
                raise MissionError(f"names agent {a}, but agents are 1..{n}", file=source, field=f"leader.informed[{k}]")
        g = np.asarray(L.gain, dtype=float)
        if g.ndim and g.shape != (len(L.informed),):
            raise MissionError(f"has {g.size} entries for {len(L.informed)} informed agents", file=source, field="leader.gain")
        if not np.all(g > 0):
            raise MissionError("must be > 0", file=source, field="leader.gain")
        acc = L.acceleration
        for attr in ("value", "amplitude"):
            if hasattr(acc, attr):
                _check_vec(getattr(acc, attr), dim, f"leader.acceleration.{attr}", source)
        if isinstance(getattr(acc, "phase", None), list):
            _check_vec(acc.phase, dim, "leader.acceleration.phase", source)
        if hasattr(acc, "points"):
            for k, pt in enumerate(acc.points):
                _check_vec(pt, dim, f"leader.acceleration.points[{k}]", source)
            if len(acc.points) < 1:
                raise MissionError("needs at least one point", file=source, field="leader.acceleration.points")
            if acc.corners == "arc":  # the arc geometry can fail (a reversal): say so at load
                from fleetctl.laws.leader import LeaderTrajectory

                try:
                    LeaderTrajectory(acc, L.position, L.velocity)
                except ValueError as e:
                    msg = str(e).removeprefix("leader waypoints: ")
                    raise MissionError(msg, file=source, field="leader.acceleration.corners") from None
    if m.obstacles:
        # the laws' parser (imported here: loading a mission without obstacles needs no laws)
        from fleetctl.laws.obstacles import ObstacleError, parse_obstacle
    for k, ob in enumerate(m.obstacles):
        if ob.sphere is not None:
            _check_vec(ob.sphere.center, dim, f"obstacles[{k}].sphere.center", source)
        else:
            _check_vec(ob.wall.point, dim, f"obstacles[{k}].wall.point", source)
            _check_vec(ob.wall.normal, dim, f"obstacles[{k}].wall.normal", source)
        try:
            parse_obstacle(ob)
        except ObstacleError as e:
            raise MissionError(e.reason, file=source, field=f"obstacles[{k}].{e.field}") from None
    if m.obstacles and m.law != "flocking":
        raise MissionError(f"obstacles are only handled by law flocking, not {m.law}", file=source, field="obstacles")
    if m.flight.origins is not None and len(m.flight.origins) != n:
        raise MissionError(f"has {len(m.flight.origins)} entries but agents.count is {n}", file=source, field="flight.origins")
    if m.goal is not None and m.goal.leader_velocity_error is not None and m.leader is None:
        raise MissionError("needs a leader (the mission has none)", file=source, field="goal.leader_velocity_error")
    if m.goal is not None and m.goal.after_s >= m.duration:
        raise MissionError(f"{m.goal.after_s:g} s is not before the duration {m.duration:g} s", file=source, field="goal.after_s")
    directed = bool(np.ptp(radius) > 0)
    return Mission(model=m, source=source, mass=mass, input_bound=ub, radius=radius, directed_sensing=directed)


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission YAML file. Raises MissionError (one line, file: field: reason)."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError("file not found", file=src) from None
    except IsADirectoryError:
        raise MissionError("is a directory, not a mission file", file=src) from None
    except (OSError, UnicodeDecodeError) as e:
        raise MissionError(f"cannot read: {e}", file=src) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise MissionError(f"YAML error at {where}{problem}", file=src) from None
    if data is None:
        raise MissionError("file is empty", file=src)
    return mission_from_dict(data, source=src)
