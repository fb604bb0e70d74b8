"""Form-up: fly the fleet to the mission's initial positions, and the executor that does it.

:class:`RampedHold` is the one executor of every position-setpoint manoeuvre of a flight
(hold after take-off, the form-up legs, the landing-spot moves): the link's setpoint streamer
moves each vehicle's setpoint toward its target at a set speed and sends it; :func:`fly_to`
re-targets it and waits until the vehicles are there. The plans come from
:mod:`fleetctl.runtime.plans`.

:func:`formup` (when the mission gives initial positions): movers fly level in their own layers
to their mission (x, y) (setpoints ramped at ``formup_speed``), then everybody goes vertical to
the mission altitude. Horizontal legs are at distinct altitudes and vertical legs at distinct
(x, y), so paths cannot cross.
"""

from __future__ import annotations

import numpy as np

from fleetctl.link import frames
from fleetctl.runtime.context import Abort, FlightContext, Interrupted, wait

ARRIVED_M = 0.4  # a vehicle is at its target within this distance [m]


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


def formup(ctx: FlightContext, hold: RampedHold, target_p: np.ndarray, final_z: np.ndarray,
           movers: np.ndarray) -> None:
    """Fly ``movers`` level to the (x, y) of ``target_p`` (N, dim), then everybody vertically
    to ``final_z`` (N,). Raises Interrupted on a signal, Abort when a leg does not converge
    within 30 s + twice its length at ``formup_speed``."""
    if not len(movers):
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
    ok, _ = fly_to(ctx, hold, a, 30 + 2 * dist / speed)
    if not ok:
        if ctx.interrupt.count:
            raise Interrupted()
        raise Abort("form-up did not converge (vehicles not at their mission positions)")
    # B: vertical to the mission altitude
    b = a.copy()
    b[:, 2] = final_z
    ok, snap = fly_to(ctx, hold, b, 30 + 2 * float(np.max(np.abs(b[:, 2] - a[:, 2]))))
    if not ok:
        if ctx.interrupt.count:
            raise Interrupted()
        raise Abort("form-up did not converge (altitude)")
    ctx.log.event("formed up", detail={"max_error_m": float(np.max(np.linalg.norm(snap.p3 - b, axis=1)))})
