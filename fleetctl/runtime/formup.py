"""Form-up: fly the fleet to the mission's initial positions, and the executor that does it.

:class:`RampedHold` is the one executor of every position-setpoint manoeuvre of a flight
(hold after take-off, the form-up legs, the landing-spot moves): the link's setpoint streamer
moves each vehicle's setpoint toward its target at a set speed and sends it; :func:`fly_to`
re-targets it and waits until the vehicles are there. The plans come from
:mod:`fleetctl.runtime.plans`.

:func:`formup` (when the mission gives initial positions): movers fly level in their own layers
to their mission (x, y) (setpoints ramped at ``formup_speed``), then everybody goes vertical to
the mission altitude. Horizontal legs are at distinct altitudes and vertical legs at distinct
(x, y), so paths cannot cross. Then :func:`settle`: the fleet holds its mission positions until
every vehicle is within ``flight.formup_tolerance`` of its own and slower than
:data:`SETTLED_SPEED` (or :data:`SETTLE_TIMEOUT_S` passed), so the law starts from the state
the ideal run starts from (PX4 SIH arrives within the 0.4 m leg tolerance while still moving;
its position hold then settles within 0.1-0.2 m in a few seconds).
"""

from __future__ import annotations

import numpy as np

from fleetctl.link import frames
from fleetctl.runtime.context import Abort, FlightContext, Interrupted, wait

ARRIVED_M = 0.4  # a vehicle is at its target within this distance [m] (form-up legs)
SETTLED_SPEED = 0.2  # settled: slower than this [m/s] ...
SETTLE_TIMEOUT_S = 10.0  # ... or this long on the run clock, whichever first


class RampedHold:
    """Setpoint streamer: position setpoints (mission ENU, (N, 3) [m]) that move toward
    ``target`` by at most ``speed`` [m/s] of vehicle time per call, sent to agents ``idx``.

    ``speed=None`` jumps to the target (a hold). Install as the link's ``streamer``; the link
    calls it every ``link.stream_period`` wall seconds (``clock.speed`` converts that to
    vehicle time).
    """

    def __init__(self, ctx: FlightContext, start: np.ndarray, target: np.ndarray, *, speed: float | None = None,
                 idx: np.ndarray | None = None):
        self.ctx = ctx
        self.sp = start.copy()
        self.target = target
        self.speed = speed
        self.idx = np.arange(ctx.n) if idx is None else idx

    def __call__(self) -> None:
        ctx = self.ctx
        step = self.speed * ctx.link.stream_period * ctx.clock.speed if self.speed is not None else 1e9
        d = self.target - self.sp
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        scale = np.minimum(1.0, step / np.maximum(dist, 1e-9))
        self.sp = self.sp + d * scale
        ctx.sink.send(self.idx, pos3=self.sp[self.idx])


def fly_to(ctx: FlightContext, hold: RampedHold, target: np.ndarray, timeout_s: float, *, which=None,
           horizontal: bool = False, allow_interrupt: bool = True, until=None):
    """Re-target ``hold`` to ``target`` (N, 3) and wait (run clock, at most ``timeout_s``)
    until the vehicles ``which`` (default all) are within :data:`ARRIVED_M` of it
    (horizontally only when ``horizontal``), or ``until()`` holds. Returns (arrived, the last
    snapshot read)."""
    hold.target = target
    rows = slice(None) if which is None else which
    cols = slice(0, 2) if horizontal else slice(None)
    last = [None]

    def there():
        snap = ctx.states.read()
        last[0] = snap
        return bool(np.all(np.linalg.norm(snap.p3[rows, cols] - target[rows, cols], axis=1) < ARRIVED_M))

    cond = there if until is None else (lambda: there() or until())
    ok = wait(ctx, cond, timeout_s, allow_interrupt=allow_interrupt)
    return ok, last[0]


def settle(ctx: FlightContext, hold: RampedHold, target: np.ndarray, tol: float,
           timeout_s: float = SETTLE_TIMEOUT_S) -> tuple[bool, float]:
    """Hold ``target`` (N, 3) [m] until every vehicle is within ``tol`` [m] of it and slower
    than :data:`SETTLED_SPEED`, at most ``timeout_s`` (run clock). Returns (settled, the largest
    position error at the end [m]); raises Interrupted on a signal."""
    hold.target = target
    err = [float("inf")]

    def still():
        snap = ctx.states.read()
        err[0] = float(np.max(np.linalg.norm(snap.p3 - target, axis=1)))
        return err[0] < tol and float(np.max(np.linalg.norm(snap.v3, axis=1))) < SETTLED_SPEED

    ok = wait(ctx, still, timeout_s)
    if ctx.interrupt.count:
        raise Interrupted()
    return ok, err[0]


def formup(ctx: FlightContext, hold: RampedHold, target_p: np.ndarray, final_z: np.ndarray,
           movers: np.ndarray, *, settle_at_target: bool = False) -> None:
    """Fly ``movers`` level to the (x, y) of ``target_p`` (N, dim), then everybody vertically
    to ``final_z`` (N,); with ``settle_at_target`` (the mission gives the positions) then
    :func:`settle` there. Raises Interrupted on a signal, Abort when a leg does not converge
    within 30 s + twice its length at ``formup_speed``."""
    if not len(movers):
        if settle_at_target:
            _settle(ctx, hold, target_p, final_z)
        return
    ctx.log.phase = "form-up"
    speed = float(ctx.flight.formup_speed)
    hold.speed = speed
    tgt = frames.lift(target_p, ctx.dim, 0.0)
    # A: level flight in layers to the mission (x, y)
    a = hold.target.copy()
    a[movers, :2] = tgt[movers, :2]
    dist = float(np.max(np.linalg.norm(a - ctx.states.read().p3, axis=1)))
    ctx.log.say(f"form-up: flying {len(movers)} vehicle(s) up to {dist:.1f} m in their layers")
    ok, snap = fly_to(ctx, hold, a, 30 + 2 * dist / speed)
    if not ok:
        if ctx.interrupt.count:
            raise Interrupted()
        raise Abort("form-up did not converge (vehicles not at their mission positions: "
                    f"{_off_by(ctx, snap, a)})")
    # B: vertical to the mission altitude
    b = a.copy()
    b[:, 2] = final_z
    ok, snap = fly_to(ctx, hold, b, 30 + 2 * float(np.max(np.abs(b[:, 2] - a[:, 2]))))
    if not ok:
        if ctx.interrupt.count:
            raise Interrupted()
        raise Abort(f"form-up did not converge (altitude: {_off_by(ctx, snap, b)})")
    ctx.log.event("formed up", detail={"max_error_m": float(np.max(np.linalg.norm(snap.p3 - b, axis=1)))})
    if settle_at_target:
        _settle(ctx, hold, target_p, final_z)


def _off_by(ctx: FlightContext, snap, target: np.ndarray) -> str:
    """Which vehicles were off ``target`` (N, 3) [m] by :data:`ARRIVED_M` or more in ``snap``
    (the last state read), as "vehicle 3 off by 0.52 m (horizontal 0.31, vertical 0.42), ..."."""
    if snap is None:
        return "no state read"
    d = snap.p3 - target
    off = np.flatnonzero(np.linalg.norm(d, axis=1) >= ARRIVED_M)
    parts = []
    for i in off:
        parts.append(f"vehicle {ctx.name(ctx.keys[i])} off by {float(np.linalg.norm(d[i])):.2f} m (horizontal "
                     f"{float(np.linalg.norm(d[i, :2])):.2f}, vertical {float(abs(d[i, 2])):.2f})")
    return ", ".join(parts) if parts else "all within the tolerance at the last reading"


def _settle(ctx: FlightContext, hold: RampedHold, target_p: np.ndarray, final_z: np.ndarray) -> None:
    tgt = frames.lift(target_p, ctx.dim, 0.0)
    tgt[:, 2] = final_z
    tol = float(ctx.flight.formup_tolerance)
    ok, err = settle(ctx, hold, tgt, tol)
    ctx.log.event("settled" if ok else "not settled (starting anyway)",
                  detail={"max_error_m": round(err, 3), "tolerance_m": tol})
