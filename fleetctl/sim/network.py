"""The communication model of the ideal simulator: neighbour states over a radio (the mission's
``network`` section), the same model the decentralised agents fly with.

The thesis's laws assume every agent knows its neighbours' *current* states exactly (instant,
perfect neighbour information). With a ``network`` section each agent instead acts on what it
last received:

* **broadcasts**: every agent broadcasts its true state (position, velocity, and the
  acceleration it applied at its last step, which the accelerating-leader laws (3.24)-(3.26),
  (3.47)-(3.49) share, Assumption 3.1) at ``rate_hz``; in ``sim`` a broadcast happens at the
  start of the first step at or after each period boundary ``k / rate_hz`` (so at most once per
  step; default, and any rate ≥ 1/dt: every step);
* **delivery**: a broadcast by j reaches receiver i only if j's true position is within
  ``range`` of i's at the send time (None: unlimited), after a delay ``latency_ms`` ± ``jitter_ms``
  (uniform), unless lost (independently per message and receiver, probability ``loss``);
  receivers read their radio at the start of each step, so a message is used from the first
  step start at or after its arrival;
* **hold**: receiver i uses the newest state of j it has received (newest by send time: a
  message overtaken by a newer one is discarded) as it is (zero-order hold, no extrapolation),
  held over the whole step (every RK4 stage), and drops j when that state is older than
  ``neighbour_timeout_s``;
* **neighbours**: Definition 3.2's hysteresis per receiver on the distance from i's own current
  (exact) position to j's last received position: j ∈ N_i stays while that distance is < r,
  joins when it is < r − ε (consensus-digraph: the fixed digraph's edges whose sender is heard).
  The neighbour sets are then per receiver (a digraph: i may hear j but not j i), so the
  summary counts edges one direction at a time;
* **start**: at t0 every receiver holds the exact t0 state of every sender within range (the
  fleet exchanged states before the start), so the initial topology is the thesis's;
* **randomness**: one generator seeded from the run's seed (``default_rng([seed, NET_STREAM])``),
  independent of the initial-condition draw: same seed, same messages, same result.

A ``network`` section that changes nothing (no range, no latency, jitter or loss, broadcasts
every step, no bandwidth limit; :func:`network_active` is False) runs the ideal loop unchanged,
bit for bit. ``bandwidth_bps`` is not modelled (the message size is the radio's, not the
law's): sim refuses it with one line. The virtual leader is known exactly by the informed
agents (it is not carried by the radio); obstacles are sensed exactly.

Shapes: N agents, n dimensions; buffers are indexed [receiver i, sender j].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleetctl.errors import MissionError
from fleetctl.graph.hysteresis import Topology
from fleetctl.graph.neighbours import Neighbours

__all__ = ["CommModel", "network_active", "NET_STREAM", "SUPPORTED_LAWS"]

#: second word of the network generator's seed (its stream is independent of the initial draw)
NET_STREAM = 0x6E6574
#: laws sim's communication model runs (flocking-directed's sensing is per agent: not modelled)
SUPPORTED_LAWS = ("flocking", "consensus-proximity", "consensus-digraph")
_TOL = 1e-9


def network_active(mission) -> bool:
    """True when the mission's ``network`` section changes what the agents know: a finite
    range, latency, jitter, loss, a broadcast rate below one per step, or a bandwidth limit.
    False without a section or with one that equals the thesis's instant, perfect information
    (then sim runs the ideal loop, bit for bit as without the section)."""
    net = mission.model.network
    if net is None:
        return False
    dt = float(mission.model.dt)
    slow = net.rate_hz is not None and net.rate_hz * dt < 1.0 - _TOL
    return bool(net.range is not None or net.latency_ms > 0 or net.jitter_ms > 0 or net.loss > 0 or slow
                or net.bandwidth_bps is not None)


@dataclass
class Counters:
    """Messages of a run (one message = one broadcast to one other agent)."""

    sent: int = 0
    out_of_range: int = 0
    lost: int = 0
    delivered: int = 0  # arrived by the end of the run
    superseded: int = 0  # arrived after a newer state of the same sender (discarded)
    timeouts: int = 0  # (receiver, sender) edges dropped because nothing newer came in time
    dropped_by_distance: int = 0  # edges dropped because the received position reached r
    age_sum: float = 0.0  # sum over used (edge, step) of the age of the state used [s]
    age_n: int = 0
    age_max: float = 0.0


class CommModel:
    """Per-receiver buffers of the neighbours' last received states and the messages in flight.

    Args:
        mission: the mission (its ``network`` section, law, radius, hysteresis).
        ctrl: the mission's Controller (``radius``, ``epsilon``, ``law``; for consensus-digraph
            the fixed digraph of ``init_topology``).
        seed: the run's seed (the generator is ``default_rng([seed, NET_STREAM])``).

    Raises MissionError (one line, naming the ``network`` field) for what sim does not model.
    """

    def __init__(self, mission, ctrl, seed: int):
        net = mission.model.network
        src = getattr(mission, "source", None)
        if mission.model.law not in SUPPORTED_LAWS:
            raise MissionError(f"sim's communication model covers laws {', '.join(SUPPORTED_LAWS)}, not "
                               f"{mission.model.law}", file=src, field="network")
        if net.bandwidth_bps is not None:
            raise MissionError("sim does not model a bandwidth limit (remove it to simulate latency, loss and range)",
                               file=src, field="network.bandwidth_bps")
        self.net = net
        self.dt = float(mission.model.dt)
        self.N = int(mission.n_agents)
        self.law = mission.model.law
        self.radius = np.asarray(ctrl.radius, float).reshape(self.N)
        self.epsilon = ctrl.epsilon
        self.range = math.inf if net.range is None else float(net.range)
        self.lat = float(net.latency_ms) / 1000.0
        self.jit = float(net.jitter_ms) / 1000.0
        self.loss = float(net.loss)
        self.timeout = float(net.neighbour_timeout_s)
        self.period = None if net.rate_hz is None or net.rate_hz * self.dt >= 1.0 - _TOL else 1.0 / float(net.rate_hz)
        self.rng = np.random.default_rng([int(seed), NET_STREAM])
        self.counts = Counters()
        self._fixed: Neighbours | None = None
        self._pending: list = []  # [t_send, arrival (N, N), p (N, n), v (N, n), a (N, n)]
        self._next_send = 0.0

    # ------------------------------------------------------------------ set-up
    def start(self, state, fixed: Neighbours | None = None) -> Topology:
        """The buffers at t0 (every receiver holds the exact t0 state of every sender within
        range) and the initial topology (Definition 3.2's N_i(t0) = {j: ‖p_i − p_j‖ < r}, or the
        fixed digraph). ``fixed``: consensus-digraph's edges."""
        p = np.asarray(state.p, float)
        v = np.asarray(state.v, float)
        a = np.zeros_like(p) if state.a is None else np.asarray(state.a, float)
        N, n = p.shape
        self.n = n
        self._fixed = fixed
        self.P = np.broadcast_to(p[None, :, :], (N, N, n)).copy()
        self.V = np.broadcast_to(v[None, :, :], (N, N, n)).copy()
        self.A = np.broadcast_to(a[None, :, :], (N, N, n)).copy()
        self.stamp = np.where(self._in_range(p), 0.0, -math.inf)
        np.fill_diagonal(self.stamp, -math.inf)
        if fixed is not None:
            self._fixed_on = np.zeros((N, N), dtype=bool)
            self._fixed_on[fixed.dst, fixed.src] = True
            self._fixed_w = np.zeros((N, N))
            self._fixed_w[fixed.dst, fixed.src] = fixed.weight
        self.on = self._heard(0.0)
        if fixed is None:
            self.on &= self._dist(p) < self.radius[:, None]
        else:
            self.on &= self._fixed_on
        self._next_send = self.period if self.period is not None else 0.0
        return self._topology(0.0)

    def _in_range(self, p) -> np.ndarray:
        """(N, N) bool: true positions of receiver i and sender j within range."""
        if not math.isfinite(self.range):
            return np.ones((p.shape[0], p.shape[0]), dtype=bool)
        d = p[:, None, :] - p[None, :, :]
        return np.sqrt(np.einsum("ijk,ijk->ij", d, d)) <= self.range

    def _dist(self, p) -> np.ndarray:
        """(N, N) distance from receiver i's own position to its copy of sender j's [m]."""
        d = p[:, None, :] - self.P
        return np.sqrt(np.einsum("ijk,ijk->ij", d, d))

    def _heard(self, t) -> np.ndarray:
        return (t - self.stamp) <= self.timeout + _TOL

    # ------------------------------------------------------------------ one step
    def update(self, t: float, state, topo: Topology) -> Topology:
        """At the start of the step at time t [s] (true ``state`` (p, v, a) of every agent):
        broadcast if due, deliver what has arrived, drop senders not heard within the timeout,
        and run the hysteresis process per receiver. Returns the topology in force over the
        step: a new object (its received states changed) whose edge set is ``topo``'s when no
        neighbour joined or left."""
        p = np.asarray(state.p, float)
        N = self.N
        c = self.counts
        if self.period is None or t >= self._next_send - _TOL:
            if self.period is not None:
                while self._next_send <= t + _TOL:
                    self._next_send += self.period
            self._broadcast(t, p, np.asarray(state.v, float),
                            np.zeros_like(p) if state.a is None else np.asarray(state.a, float))
        self._deliver(t)
        heard = self._heard(t)
        was = self.on
        if self._fixed is None:
            d = self._dist(p)
            r = self.radius[:, None]
            on = heard & np.where(was, d < r, d < r - self.epsilon)
        else:
            on = heard & self._fixed_on
        c.timeouts += int((was & ~heard).sum())
        c.dropped_by_distance += int((was & heard & ~on).sum())
        self.on = on
        new = self._topology(t)
        if np.array_equal(on, was):
            # same edge set: keep the Neighbours object (sim counts switches by edge set)
            new = Topology(topo.neighbours, new.radius, new.epsilon, fixed=new.fixed, received=new.received)
        return new

    def _broadcast(self, t, p, v, a) -> None:
        N = self.N
        c = self.counts
        reach = self._in_range(p)
        np.fill_diagonal(reach, False)
        n_msg = N * (N - 1)
        c.sent += n_msg
        c.out_of_range += int(n_msg - reach.sum())
        ok = reach
        if self.loss > 0:
            kept = self.rng.random((N, N)) >= self.loss
            c.lost += int((reach & ~kept).sum())
            ok = reach & kept
        delay = self.lat
        if self.jit > 0:
            delay = self.lat + self.rng.uniform(-self.jit, self.jit, (N, N))
        arrival = np.where(ok, t + delay, math.inf)
        self._pending.append([t, arrival, p.copy(), v.copy(), a.copy()])

    def _deliver(self, t) -> None:
        keep = []
        for msg in self._pending:
            ts, arrival, p, v, a = msg
            now = arrival <= t + _TOL
            if now.any():
                self.counts.delivered += int(now.sum())
                newer = now & (ts > self.stamp)
                self.counts.superseded += int((now & ~newer).sum())
                i, j = np.nonzero(newer)
                self.P[i, j] = p[j]
                self.V[i, j] = v[j]
                self.A[i, j] = a[j]
                self.stamp[i, j] = ts
                arrival = np.where(now, math.inf, arrival)
                msg[1] = arrival
            if np.isfinite(arrival).any():
                keep.append(msg)
        self._pending = keep

    def _topology(self, t) -> Topology:
        dst, src = np.nonzero(self.on)
        dst = dst.astype(np.int64)
        src = src.astype(np.int64)
        w = np.ones(src.shape[0]) if self._fixed is None else self._fixed_w[dst, src]
        nb = Neighbours(self.N, src, dst, w)
        if src.size:
            age = t - self.stamp[dst, src]
            c = self.counts
            c.age_sum += float(age.sum())
            c.age_n += int(age.size)
            c.age_max = max(c.age_max, float(age.max()))
        rec = (self.P[dst, src], self.V[dst, src], self.A[dst, src])
        return Topology(nb, self.radius, self.epsilon, fixed=self._fixed is not None, received=rec)

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict:
        """The ``network`` object of summary.json: the settings and the message counts."""
        c = self.counts
        net = self.net
        return {
            "model": "radio",
            "range": net.range, "latency_ms": float(net.latency_ms), "jitter_ms": float(net.jitter_ms),
            "loss": float(net.loss), "rate_hz": net.rate_hz, "neighbour_timeout_s": float(net.neighbour_timeout_s),
            "messages_sent": int(c.sent), "messages_out_of_range": int(c.out_of_range), "messages_lost": int(c.lost),
            "messages_delivered": int(c.delivered), "messages_superseded": int(c.superseded),
            "lost_fraction": (c.lost / (c.sent - c.out_of_range)) if c.sent > c.out_of_range else None,
            "neighbour_timeouts": int(c.timeouts), "edges_dropped_by_distance": int(c.dropped_by_distance),
            "mean_age_used_s": (c.age_sum / c.age_n) if c.age_n else None,
            "max_age_used_s": float(c.age_max) if c.age_n else None,
        }


def ideal_summary(mission) -> dict:
    """The ``network`` object of a run whose section changes nothing (:func:`network_active`
    False): the settings, and that the ideal loop ran."""
    net = mission.model.network
    return {"model": "ideal", "range": net.range, "latency_ms": float(net.latency_ms),
            "jitter_ms": float(net.jitter_ms), "loss": float(net.loss), "rate_hz": net.rate_hz,
            "neighbour_timeout_s": float(net.neighbour_timeout_s)}
