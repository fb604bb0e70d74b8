"""Mission file schema (YAML), validated with pydantic; unknown keys are rejected everywhere.

A mission names a law, the fleet (count, masses m_i, input bounds û_i, sensing radii r_i,
initial conditions), the graph (fixed digraph edges, or proximity graph with hysteresis ε), the
law's gains and potential, an optional virtual leader and obstacles, and the flight settings used
by ``fleetctl run``. Agents are numbered from 1 (thesis and PX4 system-id convention).

Units: metres, seconds, kilograms, mission frame ENU. Defaults are documented per field and in
README.md ("Mission format"). Per-law gains and potential keys are checked against
:mod:`fleetctl.mission.lawspec`.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

LawName = Literal["consensus-digraph", "consensus-proximity", "flocking", "flocking-directed"]
Number = float
PerAgent = Union[float, list[float]]
Vector = list[float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=False)


class Box(_Strict):
    """Axis-aligned box ``[[lo, hi], ...]`` (one pair per dimension) to draw from uniformly."""

    box: list[tuple[float, float]]

    @field_validator("box")
    @classmethod
    def _ordered(cls, v):
        for k, (lo, hi) in enumerate(v):
            if not lo <= hi:
                raise ValueError(f"box[{k}]: lower bound {lo} is above upper bound {hi}")
        return v


class Initial(_Strict):
    """Initial conditions: explicit (N, n) lists, or boxes to draw from.

    Attributes:
        position: (N, n) list [m] or ``{box: ...}``. Default: a line along x spaced 0.8·d.
        velocity: (N, n) list [m/s] or ``{box: ...}``. Default: zero.
        resample_until_valid: redraw random conditions until the theorem's preconditions hold
            (as the thesis's examples do): ``true`` = every condition of ``fleetctl check``
            must hold; a list of strings = only the conditions whose name contains one of them
            (case-insensitive), e.g. ``[connected]`` as in Examples 3.5-3.7. Default false.
        max_draws: how many draws before giving up with a clear error. Default 2000.
    """

    position: Union[list[list[float]], Box, None] = None
    velocity: Union[list[list[float]], Box, None] = None
    resample_until_valid: Union[bool, list[str]] = False
    max_draws: int = Field(2000, ge=1)


class Agents(_Strict):
    """The fleet. ``mass``, ``input_bound`` and ``sensing_radius`` are a number or a per-agent list.

    Attributes:
        count: N >= 1.
        mass: m_i > 0 [kg] (3.1). Default 1.
        input_bound: û_i > 0 [N, i.e. m/s² for unit mass] or null for unbounded laws. Default null.
        sensing_radius: r or r_i > 0 [m]. Default 2.
        kind: vehicle kind per agent for ``run``/``sitl``: ``quad`` or ``rover``. Default quad.
    """

    count: int = Field(..., ge=1, le=100000)
    mass: PerAgent = 1.0
    input_bound: PerAgent | None = None
    sensing_radius: PerAgent = 2.0
    kind: Union[Literal["quad", "rover"], list[Literal["quad", "rover"]]] = "quad"
    initial: Initial = Initial()


class Graph(_Strict):
    """Fixed digraph for ``consensus-digraph``: ``edges`` are ``[j, i]`` pairs meaning agent i
    receives from agent j (1-based), with optional positive ``weights`` a_ij (default 1)."""

    edges: list[tuple[int, int]] | None = None
    weights: list[float] | None = None


class _Accel(_Strict):
    pass


class AccelNone(_Accel):
    """Constant velocity leader: a_0 = 0."""

    kind: Literal["none"]


class AccelConstant(_Accel):
    """Constant acceleration ``value`` [m/s²]."""

    kind: Literal["constant"]
    value: Vector


class AccelTurn(_Accel):
    """Velocity rotating at ``angular_rate`` ω [rad/s] about +z: a circle of radius |v0|/ω.

    With position (0, 1), velocity (-1, 0) and ω = 1 this is the unit circle of Examples 3.3,
    3.4 and 3.7 (v_0(t) = [-cos t, -sin t]). In 1-D (Example 3.4) the x component is used.
    """

    kind: Literal["turn"]
    angular_rate: float


class AccelSinusoid(_Accel):
    """a_0(t) = amplitude · sin(2π·frequency·t + phase) per axis [m/s²]; ``phase`` [rad] is one
    number or one per axis (Example 3.7: amplitude [-5, -1], frequency 1/(2π), phase
    [0, π/2] gives f = [-5 sin t, -cos t])."""

    kind: Literal["sinusoid"]
    amplitude: Vector
    frequency: float = Field(..., gt=0)
    phase: Union[float, Vector] = 0.0


class AccelWaypoints(_Accel):
    """Fly through ``points`` [m] at ``speed`` [m/s] with at most ``max_accel`` [m/s²]; holds at
    the last point. ``corners``: ``stop`` (default: stop at each point, smooth acceleration) or
    ``arc`` (pass each corner on a tangent arc of radius V²/max_accel at constant speed; see
    :mod:`fleetctl.laws.leader`)."""

    kind: Literal["waypoints"]
    points: list[Vector]
    speed: float = Field(..., gt=0)
    max_accel: float = Field(0.5, gt=0)
    corners: Literal["stop", "arc"] = "stop"


LeaderAccel = Annotated[
    Union[AccelNone, AccelConstant, AccelTurn, AccelSinusoid, AccelWaypoints],
    Field(discriminator="kind"),
]


class Leader(_Strict):
    """Virtual leader (agent 0). ``position``/``velocity`` are p_0(t0), v_0(t0); ``acceleration``
    gives its motion (default none = constant velocity); ``informed`` lists the agent ids
    (1-based) that see it; ``gain`` is h_i (number or per-informed-agent list)."""

    position: Vector
    velocity: Vector | None = None
    acceleration: LeaderAccel = AccelNone(kind="none")
    informed: list[int]
    gain: PerAgent = 1.0
    feedforward: bool | None = None  # consensus laws: true = (3.24)/(3.49), false = (3.17)/(3.43); default: iff accelerating


class Sphere(_Strict):
    center: Vector
    radius: float = Field(..., gt=0)


class Wall(_Strict):
    """Half-space boundary through ``point`` with unit ``normal`` pointing into free space."""

    point: Vector
    normal: Vector


class Obstacle(_Strict):
    """One of ``{sphere: {center, radius}}`` or ``{wall: {point, normal}}``."""

    sphere: Sphere | None = None
    wall: Wall | None = None

    @model_validator(mode="after")
    def _one(self):
        if (self.sphere is None) == (self.wall is None):
            raise ValueError("an obstacle is exactly one of 'sphere' or 'wall'")
        return self


class Potential(_Strict):
    """Artificial potential function parameters.

    Attributes:
        kind: APF family; default per law (``bounded`` (3.31) for consensus-proximity,
            ``flocking`` (4.18) for flocking, ``directed`` for flocking-directed).
        desired_distance: d [m] (4.18); default r/2.
        psi_max: ψ̂, the APF's maximum value; default 100 (consensus) / 1 (flocking).
        obstacle_distance: r_o [m], obstacle-APF range (4.27), (4.33); default r (as the thesis).
        obstacle_psi_max: ψ̂_o; default psi_max.
    """

    kind: str | None = None
    desired_distance: float | None = Field(None, gt=0)
    psi_max: float | None = Field(None, gt=0)
    obstacle_distance: float | None = Field(None, gt=0)
    obstacle_psi_max: float | None = Field(None, gt=0)


class Geofence(_Strict):
    """A box ``[[lo, hi], ...]`` in mission ENU [m], or a vertical cylinder."""

    box: list[tuple[float, float]] | None = None
    cylinder_center: Vector | None = None
    cylinder_radius: float | None = Field(None, gt=0)
    z_max: float | None = None


class Goal(_Strict):
    """When the mission is done (see :mod:`fleetctl.goal`): every tolerance given holds
    together for ``hold_s`` seconds, not before ``after_s``. ``run`` then ends the flight;
    ``sim`` reports the time (``goal_reached_t``).

    Attributes:
        velocity_spread: 2·max_i ‖v_i − v̄‖ below this [m/s] (alignment).
        position_spread: 2·max_i ‖(p_i − o_i) − mean‖ below this [m] (agreement; o = offsets).
        leader_velocity_error: max_i ‖v_i − v_0‖ below this [m/s] (needs a leader).
        hold_s: for this long [s]. Default 2.
        after_s: not before this mission time [s]. Default 0.
    """

    velocity_spread: float | None = Field(None, gt=0)
    position_spread: float | None = Field(None, gt=0)
    leader_velocity_error: float | None = Field(None, gt=0)
    hold_s: float = Field(2.0, ge=0)
    after_s: float = Field(0.0, ge=0)

    @model_validator(mode="after")
    def _some(self):
        if self.velocity_spread is None and self.position_spread is None and self.leader_velocity_error is None:
            raise ValueError("give at least one of velocity_spread, position_spread, leader_velocity_error")
        return self


class Flight(_Strict):
    """Settings for ``fleetctl run`` (ignored by ``sim``).

    Attributes:
        rate_hz: outer-loop rate [Hz]. Default 20.
        setpoint_mode: ``velocity`` (integrate u into a commanded velocity, with acceleration
            feed-forward; default) or ``acceleration`` (u_i/m_i as acceleration setpoint).
        altitude: flight altitude for 2-D missions [m above home]. Default 5.
        altitude_stagger: extra altitude per vehicle index [m] for 2-D missions. Default 0.
        end_action: ``land`` or ``return``. Default land.
        lost_timeout_s: heartbeat/telemetry age after which a vehicle is lost [s]. Default 1.5.
        on_lost: ``continue | hold-all | land-all``. Default hold-all.
        on_breach: policy when a runtime theorem monitor is breached. Default hold-all.
        act_on: the breaches that trigger ``on_breach`` (the others are logged only):
            ``separation``, ``obstacle``, ``connectivity``, ``input_bound``, ``geofence``
            (default) and ``edge_lost``, ``energy_increase`` (off by default: on real vehicles
            edges at the hysteresis threshold and energy rises of a few percent come from
            tracking errors, not from the law).
        min_separation: the smallest true distance between vehicles [m] (also ``sim``'s and
            the campaigns' collision distance, hence the thesis-scale default 0.3); ``run``'s
            separation monitor breaches when an estimated distance minus the margin
            2·``position_uncertainty`` is below it (with the defaults: at 0.96 m estimated).
        geofence: optional geofence.
        origins: per-vehicle local-frame origins in mission ENU [m] (for vehicles without GPS).
        velocity_leash: velocity mode: max ‖v_cmd − v_measured‖ [m/s]. Default 1.
        formup_speed: form-up horizontal setpoint speed [m/s]. Default 2.
        layer_gap: vertical gap between form-up layers [m] (plus min_separation). Default 1.
        drag_coefficient: the vehicles' linear drag k [1/s] (a_drag = −k·v), compensated in the
            setpoints' acceleration (velocity mode: k·v_cmd feed-forward; acceleration mode:
            k·v). Default 1 (PX4 SIH's quadrotor, SIH_KDV 1 N/(m/s) on 1 kg); 0: none.
        error_compensation: velocity mode: shift the horizontal velocity setpoint by the state
            filter's estimate of the autopilot's velocity error, so that the vehicle's true
            velocity (not its estimate) follows the law (needs ``state_filter: kalman``).
            Default true.
        state_filter: ``kalman`` (per-vehicle Kalman filter of the truth behind the autopilot's
            estimate; default) or ``raw`` (the telemetry as it comes).
        estimate_error: the autopilot's estimate-error model of the state filter: ``tuned``
            (PX4 SIH with EKF2 matched to its IMU noise: 0.08 m horizontal RMS per vehicle;
            default) or ``px4-default`` (PX4's default EKF2 on SIH: 0.24 m).
        position_uncertainty: RMS error u of the estimated relative position of two vehicles
            [m] the monitors allow for: the separation monitor acts on distance − 2u, the
            geofence on each position moved 2u/√2 outwards. Default 0.33 (measured on PX4 SIH
            with PX4's default EKF2, each vehicle with its own origin; 0.11 with the tuned
            EKF2; about 0.7 for two 0.5 m GPS-grade estimates).
        formup_tolerance: the outer loop starts once every vehicle is within this of its
            mission position (and slower than 0.2 m/s), or after 10 s of trying [m]. Default 0.2.
        estimator: estimate-error profile of the bundled mock's vehicles (``tuned``: PX4 SIH
            with a matched EKF2, the mock's default; ``px4-default``: PX4 out of the box, which
            drifts; ``ideal``: exact states). Default: the mock's (tuned). Ignored with
            ``--connect`` (real vehicles have their own estimator).
    """

    rate_hz: float = Field(20.0, gt=0, le=200)
    setpoint_mode: Literal["velocity", "acceleration"] = "velocity"
    altitude: float = 5.0
    altitude_stagger: float = 0.0
    end_action: Literal["land", "return"] = "land"
    lost_timeout_s: float = Field(1.5, gt=0)
    on_lost: Literal["continue", "hold-all", "land-all"] = "hold-all"
    on_breach: Literal["continue", "hold-all", "land-all"] = "hold-all"
    act_on: list[Literal["separation", "obstacle", "connectivity", "input_bound", "geofence", "edge_lost",
                         "energy_increase"]] = ["separation", "obstacle", "connectivity", "input_bound", "geofence"]
    min_separation: float = Field(0.3, ge=0)
    geofence: Geofence | None = None
    origins: list[Vector] | None = None
    velocity_leash: float = Field(1.0, gt=0)
    formup_speed: float = Field(2.0, gt=0)
    layer_gap: float = Field(1.0, gt=0)
    drag_coefficient: float = Field(1.0, ge=0, le=20)
    state_filter: Literal["kalman", "raw"] = "kalman"
    error_compensation: bool = True
    estimate_error: Literal["tuned", "px4-default"] = "tuned"
    position_uncertainty: float = Field(0.33, ge=0)
    formup_tolerance: float = Field(0.2, gt=0)
    estimator: Literal["tuned", "px4-default", "ideal"] | None = None


class Network(_Strict):
    """The radio that carries neighbour states between vehicles (decentralised flight, and the
    ideal simulator's communication model). Every vehicle broadcasts its state at ``rate_hz``;
    a broadcast reaches vehicle i only if the sender is within ``range`` of i (true positions),
    after ``latency_ms`` ± ``jitter_ms`` (uniform), unless lost (probability ``loss``, per
    message and receiver, independent). The thesis's proximity graph assumes range ≥ r_i,
    zero latency and no loss.

    Attributes:
        range: communication range [m]; default: unlimited (the sensing radius then decides
            who is a neighbour, as in the thesis).
        latency_ms: mean one-way delay [ms]. Default 0.
        jitter_ms: delay spread, uniform in ±jitter [ms]. Default 0.
        loss: probability a message is lost, 0 <= loss < 1. Default 0.
        rate_hz: broadcast rate per vehicle [Hz]; default: the outer-loop rate
            (``flight.rate_hz``; in ``sim`` every step).
        bandwidth_bps: optional limit per channel [bit/s]; messages over it are dropped.
        neighbour_timeout_s: a neighbour not heard for this long is gone [s]. Default 0.5.
    """

    range: float | None = Field(None, gt=0)
    latency_ms: float = Field(0.0, ge=0)
    jitter_ms: float = Field(0.0, ge=0)
    loss: float = Field(0.0, ge=0, lt=1)
    rate_hz: float | None = Field(None, gt=0, le=200)
    bandwidth_bps: float | None = Field(None, gt=0)
    neighbour_timeout_s: float = Field(0.5, gt=0)

    @model_validator(mode="after")
    def _jitter(self):
        if self.jitter_ms > self.latency_ms:
            raise ValueError(f"jitter_ms {self.jitter_ms:g} is above latency_ms {self.latency_ms:g} (a delay cannot be negative)")
        return self


class MissionModel(_Strict):
    """The whole mission file. See README "Mission format".

    ``hysteresis`` ε [m] (Definition 3.2), default: flocking r − d, consensus-proximity 0.2·r
    (see ``fleetctl.laws.controller.default_epsilon``); must be below the sensing radius.
    """

    name: str
    description: str = ""
    law: LawName
    dim: Literal[1, 2, 3] = 2
    duration: float = Field(..., gt=0)
    dt: float = Field(0.01, gt=0)
    seed: int = 0
    agents: Agents
    graph: Graph | None = None
    hysteresis: float | None = Field(None, gt=0)
    gains: dict[str, Union[float, list[float]]] = {}
    offsets: list[list[float]] | None = None
    leader: Leader | None = None
    obstacles: list[Obstacle] = []
    potential: Potential = Potential()
    goal: Goal | None = None
    flight: Flight = Flight()
    network: Network | None = None
