"""``fleetctl run --foxglove [HOST:]PORT``: the flight live in Foxglove (WebSocket server).

:class:`FoxgloveLive` owns the server (``foxglove-sdk``, protocol ``foxglove.sdk.v1`` on
``ws://HOST:PORT``, default 127.0.0.1:8765; opened by the session, stopped at its close). The
outer loop's observer (:class:`FoxgloveObserver`, one of
:func:`fleetctl.runtime.observers.default_observers`) publishes the channels of
:mod:`fleetctl.logs.foxglove` at every tick.

Cost on the loop: ``on_tick`` only copies the tick's arrays (N × 3 floats, the edges) into a
one-slot mailbox; a publisher thread builds and logs the messages (the SDK encodes and sends
them from its own threads). When the publisher is still busy with an older tick, the newer
tick replaces the waiting one (counted in ``skipped``): a slow viewer never slows the loop.
Only channels a client subscribed to are built (nothing is built with no client connected).
The publisher releases the interpreter between vehicles so that a tick that starts while it
works waits at most one vehicle's messages.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from fleetctl.errors import LinkError
from fleetctl.link import frames


def parse_address(text: str | int | None, default_port: int = 8765) -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` -> (host, port); host 127.0.0.1 unless given. UsageError-like
    :class:`~fleetctl.errors.FleetctlError` (exit 2) naming ``--foxglove``."""
    from fleetctl.errors import UsageError

    if text is None or text == "":
        return "127.0.0.1", default_port
    s = str(text).strip()
    host, _, port = s.rpartition(":")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UsageError(f"--foxglove {text}: expected PORT or HOST:PORT (port 0-65535)")
    return host or "127.0.0.1", int(port)


class FoxgloveLive:
    """The live server of one flight. Constructor opens nothing; :meth:`start` binds.

    Args:
        host, port: where to listen (port 0 = any free port; :attr:`port` tells which).
        rate_hz: at most this many publications per second (the loop's ticks in between are
            skipped).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, rate_hz: float = 20.0):
        self.host = host
        self.req_port = int(port)
        self.rate_hz = float(rate_hz)
        self.server = None
        self.ctx = None
        self.clients: set = set()
        self.observers: list = []

    def start(self) -> "FoxgloveLive":
        from fleetctl.logs.foxglove import _fox

        fox, _, _ = _fox()
        from foxglove.websocket import ServerListener

        live = self

        class _Listener(ServerListener):
            def on_subscribe(self, client, channel):
                live.clients.add(client.id)

        self.ctx = fox.Context()
        try:
            self.server = fox.start_server(name="fleetctl", host=self.host, port=self.req_port, context=self.ctx,
                                           server_listener=_Listener())
        except Exception as e:
            raise LinkError(f"--foxglove {self.host}:{self.req_port}: cannot serve: {e}") from None
        return self

    @property
    def port(self) -> int:
        return int(self.server.port) if self.server is not None else self.req_port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def observer(self, ctx) -> "FoxgloveObserver":
        o = FoxgloveObserver(self, ctx)
        self.observers.append(o)
        return o

    def stop(self) -> None:
        for o in self.observers:
            o.close()
        if self.server is not None:
            try:
                self.server.stop()
            except Exception:  # pragma: no cover
                pass
            self.server = None

    def summary(self) -> dict:
        pub = sum(o.published for o in self.observers)
        skip = sum(o.skipped for o in self.observers)
        errs = [o.error for o in self.observers if o.error]
        return {"url": self.url, "clients": len(self.clients), "published_ticks": pub, "skipped_ticks": skip,
                "publish_ms_mean": None if not pub else round(sum(o.busy_s for o in self.observers) / pub * 1e3, 3),
                "error": errs[0] if errs else None}


class FoxgloveObserver:
    """Outer-loop observer: hands each tick to the publisher thread (see module docstring)."""

    def __init__(self, live: FoxgloveLive, ctx):
        from fleetctl.laws.obstacles import parse_obstacles
        from fleetctl.logs.foxglove import FleetChannels

        self.live = live
        self.ctx = ctx
        m = ctx.mission
        n = ctx.n
        bounds = None if m.input_bound is None else np.asarray(m.input_bound, float)
        obstacles = parse_obstacles(m.model.obstacles)
        self.ch = FleetChannels(n, ref=ctx.ref, context=live.ctx, labels=[f"sysid {s}" for s in ctx.sysids],
                                meta=[{"sysid": k.sysid, "link": ctx.link.specs[k.link].url} for k in ctx.keys],
                                bounds=bounds, min_separation=float(ctx.flight.min_separation),
                                obstacles=obstacles if obstacles else None, setpoint_kind=ctx.flight.setpoint_mode)
        self.keys = list(ctx.keys)
        self.min_gap = 1.0 / live.rate_hz if live.rate_hz > 0 else 0.0
        self._slot = None
        self._cv = threading.Condition()
        self._stop = False
        self._last = -np.inf
        self.published = 0
        self.skipped = 0
        self.busy_s = 0.0
        self.error = None
        self._th = threading.Thread(target=self._run, name="foxglove-publisher", daemon=True)
        self._th.start()

    # -- loop side (cheap)
    def on_tick(self, k) -> None:
        now = time.monotonic()
        if now - self._last < self.min_gap:
            return
        self._last = now
        n, dim = self.ctx.n, self.ctx.dim
        u = np.full((n, dim), np.nan)
        u[k.idx] = k.u
        sp = np.full((n, dim), np.nan)
        sp[k.idx] = k.setpoint
        nb = k.topo.neighbours
        edges = np.stack([k.idx[nb.src], k.idx[nb.dst]])
        snap = (k.t, time.time_ns(), k.p3.copy(), k.v3.copy(), k.alive.copy(), u, sp, edges,
                None if k.leader is None else np.asarray(k.leader.p, float).copy())
        with self._cv:
            if self._slot is not None:
                self.skipped += 1
            self._slot = snap
            self._cv.notify()

    def on_idle(self, k) -> None:
        pass

    # -- publisher thread
    def _run(self) -> None:
        while True:
            with self._cv:
                while self._slot is None and not self._stop:
                    self._cv.wait(0.5)
                if self._stop:
                    return
                snap, self._slot = self._slot, None
            w0 = time.perf_counter()
            try:
                self._publish(snap)
                self.published += 1
            except Exception as e:  # never into the loop; reported in summary.json
                if self.error is None:
                    self.error = f"{type(e).__name__}: {e}"
            self.busy_s += time.perf_counter() - w0

    def _publish(self, snap) -> None:
        from fleetctl.logs.foxglove import FleetFrame

        t, t_ns, p3, v3, alive, u, sp, edges, leader_p = snap
        ch, ctx = self.ch, self.ctx
        vs = ctx.link.vehicles
        yaw = np.array([getattr(vs.get(k), "yaw", np.nan) for k in self.keys], float)
        yaw_enu = frames.yaw_ned_to_enu(yaw)
        q = frames.quaternion_yaw_enu(np.where(np.isfinite(yaw_enu), yaw_enu, 0.0))
        which = np.flatnonzero(alive)
        # one vehicle at a time, releasing the interpreter in between (the loop thread first)
        for i in which.tolist():
            ch.positions(t_ns, p3, v3, quat=q, which=[i], only_subscribed=True)
            ch.control(t, t_ns, u, sp, which=[i], only_subscribed=True)
            time.sleep(0)
        un = np.linalg.norm(u, axis=1)
        b = ch.bounds
        lp = None
        if leader_p is not None:
            lp = frames.lift(leader_p[None], ctx.dim, float(np.nanmean(p3[alive, 2])) if alive.any() else 0.0)[0]
        ch.fleet(FleetFrame(t=t, t_ns=t_ns, p3=p3, v3=v3, alive=alive, edges=edges,
                            u_ratio=None if b is None else un / b, u_norm=un, leader_p3=lp), only_subscribed=True)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._th.join(timeout=2.0)
