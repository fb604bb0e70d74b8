"""The swarm radio: a simulated vehicle-to-vehicle network between the mock's vehicles.

Each vehicle has a radio modem reached on a UDP port of its own (``base_port + i``, bound on
``bind_host``), as a companion computer reaches a telemetry radio on a serial or UDP port.
Whatever a vehicle's companion sends to its modem is a *broadcast*: the radio delivers a copy
to every other vehicle's modem (to the address that last sent from it) unless

* the two vehicles' TRUE positions (the mock's physics, not the estimates) are farther apart
  than ``range_m`` (None: unlimited), measured when the message is sent;
* the copy is lost (probability ``loss``, independent per message and receiver);
* the sender's channel is over ``bandwidth_bps`` (a token bucket of one second per sender;
  the message is dropped for every receiver);
* a fault cut the sender's or receiver's radio (:meth:`SwarmRadio.inject`).

A delivered copy arrives after ``latency_ms`` ± ``jitter_ms`` (uniform). Every modem also
sends a RADIO_STATUS (MAVLink #109, component MAV_COMP_ID_TELEMETRY_RADIO) to its vehicle once
a second, as SiK radios do, so a companion tells "nobody in range" from "my radio is gone".

The ground monitor port (``monitor_port``) listens to everything (no range, delay or loss: the
ground station's radio is ideal); what it sends is delivered to every vehicle at once (a stop
broadcast). Datagrams are forwarded as they came (one or more MAVLink packets each).

Time: delays are wall time (the radio runs beside a mock at speed 1); fault times are on
``clock()`` (the mock's sim time when run with it). This module never imports fleetctl.

Stand-alone (``python -m sitl_mock.radio --vehicles N --radio-base-port B ...``, beside real
PX4 SITL, which has no swarm radio): without a simulator's truth the range is measured on the
positions the vehicles themselves broadcast (the last UTM_GLOBAL_POSITION heard from each
modem; :class:`ReportedPositions`); a vehicle not heard yet is out of everybody's range.
"""

from __future__ import annotations

import heapq
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RadioConfig", "SwarmRadio", "ReportedPositions", "main"]

MSG_RADIO_STATUS = 109
COMP_RADIO = 68  # MAV_COMP_ID_TELEMETRY_RADIO
STATUS_PERIOD_S = 1.0
POSITION_CACHE_S = 0.01  # true positions are re-read at most this often


@dataclass
class RadioConfig:
    """Attributes:
        n: vehicles. base_port: vehicle i's modem is UDP ``base_port + i``. bind_host: address.
        range_m: communication range [m] (None: unlimited). latency_ms, jitter_ms: one-way
        delay and its uniform spread [ms]. loss: per message and receiver. bandwidth_bps: per
        sender channel [bit/s] or None. monitor_port: the ground monitor's port or None.
        seed: randomness of loss and jitter. sysids: the vehicles' system ids (RADIO_STATUS).
    """

    n: int
    base_port: int = 15540
    bind_host: str = "127.0.0.1"
    range_m: float | None = None
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    bandwidth_bps: float | None = None
    monitor_port: int | None = None
    seed: int = 0
    sysids: list = field(default_factory=list)

    def validate(self) -> None:
        if self.n < 1:
            raise ValueError(f"radio: need at least one vehicle, got {self.n}")
        if self.range_m is not None and not self.range_m > 0:
            raise ValueError(f"--radio-range must be > 0 m, got {self.range_m:g}")
        if not 0 <= self.loss < 1:
            raise ValueError(f"--radio-loss must be in [0, 1), got {self.loss:g}")
        if self.latency_ms < 0 or self.jitter_ms < 0 or self.jitter_ms > self.latency_ms:
            raise ValueError(f"--radio-latency-ms/--radio-jitter-ms: need 0 <= jitter ({self.jitter_ms:g}) "
                             f"<= latency ({self.latency_ms:g})")
        if self.bandwidth_bps is not None and not self.bandwidth_bps > 0:
            raise ValueError(f"--radio-bandwidth-bps must be > 0, got {self.bandwidth_bps:g}")

    def port(self, i: int) -> int:
        return self.base_port + i


class SwarmRadio:
    """The radio (see the module docstring). ``positions()`` -> (n, 3) true positions [m] in
    any Cartesian frame, read only when the radio has a range and never under a lock the
    simulator's loop holds (:meth:`sitl_mock.fleet.MockFleet.true_positions`: a radio blocked on
    the physics forwards nothing and sends no RADIO_STATUS, and every companion finds its radio
    silent at once); ``clock()`` -> seconds (fault times). Constructors open nothing:
    :meth:`start` binds and runs a thread, :meth:`stop` ends it."""

    def __init__(self, config: RadioConfig, positions, clock=time.monotonic):
        config.validate()
        self.cfg = config
        self.positions = positions
        self.clock = clock
        self.rng = np.random.default_rng([int(config.seed), 0x5AD10])
        self.socks: list[socket.socket] = []
        self.peers: list = [None] * config.n
        self.monitor = None
        self.monitor_peer = None
        self._queue: list = []
        self._seq = 0
        self._lock = threading.Lock()
        self._faults: list = []   # (vehicle, t0, t1)
        self._tokens = np.full(config.n, float(config.bandwidth_bps or 0.0))
        self._tok_t = time.monotonic()
        self._pos = None
        self._pos_t = -1.0
        self._stop = threading.Event()
        self._thread = None
        self.on_packet = getattr(positions, "observe", None)  # ReportedPositions hears every packet
        self.counters = {"rx": 0, "delivered": 0, "out_of_range": 0, "lost": 0, "over_bandwidth": 0,
                         "cut": 0, "monitor_rx": 0}
        from pymavlink.dialects.v20 import common as mavlink

        self._mav = []
        for i in range(config.n):
            sid = config.sysids[i] if i < len(config.sysids) else 1 + i % 240
            self._mav.append(mavlink.MAVLink(None, srcSystem=sid, srcComponent=COMP_RADIO))

    # ------------------------------------------------------------------ control
    def start(self) -> "SwarmRadio":
        c = self.cfg
        try:
            for i in range(c.n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind((c.bind_host, c.port(i)))
                s.setblocking(False)
                self.socks.append(s)
            if c.monitor_port is not None:
                m = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                m.bind((c.bind_host, c.monitor_port))
                m.setblocking(False)
                self.monitor = m
        except OSError:
            self.close()
            raise
        self._thread = threading.Thread(target=self._run, name="sitl_mock-radio", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 3.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.close()

    def close(self) -> None:
        for s in self.socks + ([self.monitor] if self.monitor else []):
            try:
                s.close()
            except OSError:
                pass
        self.socks, self.monitor = [], None

    def inject(self, vehicle: int, down_from: float = 0.0, down_for: float | None = None) -> None:
        """Cut vehicle ``vehicle``'s radio (0-based) from ``down_from`` on ``clock()`` for
        ``down_for`` seconds (None: for good): nothing it sends goes out, nothing reaches it,
        its RADIO_STATUS stops."""
        if not 0 <= vehicle < self.cfg.n:
            raise ValueError(f"radio fault: vehicle {vehicle} outside 0..{self.cfg.n - 1}")
        t1 = float("inf") if down_for is None else float(down_from) + float(down_for)
        with self._lock:
            self._faults.append((int(vehicle), float(down_from), t1))

    def _cut(self, i: int, now: float) -> bool:
        return any(v == i and t0 <= now < t1 for v, t0, t1 in self._faults)

    # ------------------------------------------------------------------ the loop
    def _true_positions(self) -> np.ndarray:
        now = time.monotonic()
        if self._pos is None or now - self._pos_t > POSITION_CACHE_S:
            self._pos = np.asarray(self.positions(), float)
            self._pos_t = now
        return self._pos

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        for i, s in enumerate(self.socks):
            sel.register(s, selectors.EVENT_READ, i)
        if self.monitor is not None:
            sel.register(self.monitor, selectors.EVENT_READ, -1)
        next_status = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                timeout = min(0.05, max(0.0, next_status - now))
                if self._queue:
                    timeout = min(timeout, max(0.0, self._queue[0][0] - now))
                for key, _ in sel.select(timeout):
                    i = key.data
                    while True:
                        try:
                            data, addr = key.fileobj.recvfrom(65535)
                        except (BlockingIOError, InterruptedError):
                            break
                        except OSError:
                            break
                        if i < 0:
                            self.monitor_peer = addr
                            self._from_monitor(data)
                        else:
                            self.peers[i] = addr
                            self._broadcast(i, data)
                now = time.monotonic()
                while self._queue and self._queue[0][0] <= now:
                    _, _, j, data = heapq.heappop(self._queue)
                    self._send(j, data)
                if now >= next_status:
                    next_status = now + STATUS_PERIOD_S
                    self._status()
        finally:
            sel.close()

    def _send(self, j: int, data: bytes) -> None:
        if self._cut(j, self.clock()):
            self.counters["cut"] += 1
            return
        peer = self.peers[j]
        if peer is None:
            return
        try:
            self.socks[j].sendto(data, peer)
            self.counters["delivered"] += 1
        except OSError:
            pass

    def _from_monitor(self, data: bytes) -> None:
        self.counters["monitor_rx"] += 1
        for j in range(self.cfg.n):
            self._send(j, data)

    def _broadcast(self, i: int, data: bytes) -> None:
        c = self.cfg
        self.counters["rx"] += 1
        if self.on_packet is not None:
            self.on_packet(i, data)
        if self.monitor is not None and self.monitor_peer is not None:
            try:
                self.monitor.sendto(data, self.monitor_peer)
            except OSError:
                pass
        now_c = self.clock()
        if self._cut(i, now_c):
            self.counters["cut"] += 1
            return
        if c.bandwidth_bps is not None:
            t = time.monotonic()
            self._tokens = np.minimum(self._tokens + (t - self._tok_t) * c.bandwidth_bps, c.bandwidth_bps)
            self._tok_t = t
            bits = 8 * (len(data) + 28)  # UDP/IP header: what the channel carries
            if self._tokens[i] < bits:
                self.counters["over_bandwidth"] += 1
                return
            self._tokens[i] -= bits
        others = np.array([j for j in range(c.n) if j != i], dtype=np.int64)
        if c.range_m is not None and others.size:
            pos = self._true_positions()
            d = np.linalg.norm(pos[others] - pos[i], axis=1)
            near = d <= c.range_m
            self.counters["out_of_range"] += int((~near).sum())
            others = others[near]
        if c.loss > 0 and others.size:
            keep = self.rng.random(others.size) >= c.loss
            self.counters["lost"] += int((~keep).sum())
            others = others[keep]
        if not others.size:
            return
        if c.latency_ms <= 0:
            for j in others:
                self._send(int(j), data)
            return
        delay = (c.latency_ms + c.jitter_ms * self.rng.uniform(-1.0, 1.0, others.size)) / 1000.0
        t = time.monotonic()
        for j, dl in zip(others, delay):
            self._seq += 1
            heapq.heappush(self._queue, (t + float(dl), self._seq, int(j), data))

    def _status(self) -> None:
        now_c = self.clock()
        for j in range(self.cfg.n):
            if self.peers[j] is None or self._cut(j, now_c):
                continue
            msg = self._mav[j].radio_status_encode(rssi=200, remrssi=200, txbuf=100, noise=20, remnoise=20,
                                                   rxerrors=0, fixed=0)
            try:
                self.socks[j].sendto(msg.pack(self._mav[j]), self.peers[j])
            except OSError:
                pass


class ReportedPositions:
    """Positions (n, 3) [m, NED about the first fix] from the UTM_GLOBAL_POSITION each
    vehicle broadcasts (stand-alone radio); NaN (out of every range) until heard."""

    def __init__(self, n: int):
        from pymavlink.dialects.v20 import common as mavlink

        self.p = np.full((n, 3), np.nan)
        self.ref = None
        self._parsers = [mavlink.MAVLink(None) for _ in range(n)]
        for m in self._parsers:
            m.robust_parsing = True

    def observe(self, i: int, data: bytes) -> None:
        try:
            msgs = self._parsers[i].parse_buffer(data) or []
        except Exception:
            return
        for m in msgs:
            if m.get_msgId() != 340:
                continue
            lat, lon, alt = m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0
            if self.ref is None:
                self.ref = (lat, lon, alt)
            r = 6371000.0
            la0, lo0, al0 = self.ref
            self.p[i] = (np.radians(lat - la0) * r, np.radians(lon - lo0) * r * np.cos(np.radians(la0)), al0 - alt)

    def __call__(self) -> np.ndarray:
        return self.p


def main(argv=None) -> int:
    """``python -m sitl_mock.radio``: the swarm radio alone (see the module docstring)."""
    import argparse
    import signal
    import sys

    p = argparse.ArgumentParser(prog="python -m sitl_mock.radio", description="The swarm radio alone (no mock).")
    p.add_argument("--vehicles", type=int, required=True)
    p.add_argument("--radio-base-port", type=int, required=True)
    p.add_argument("--radio-range", type=float, default=None)
    p.add_argument("--radio-latency-ms", type=float, default=0.0)
    p.add_argument("--radio-jitter-ms", type=float, default=0.0)
    p.add_argument("--radio-loss", type=float, default=0.0)
    p.add_argument("--radio-bandwidth-bps", type=float, default=None)
    p.add_argument("--radio-monitor-port", type=int, default=None)
    p.add_argument("--bind", default="127.0.0.1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None)
    try:
        a = p.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    cfg = RadioConfig(n=a.vehicles, base_port=a.radio_base_port, bind_host=a.bind, range_m=a.radio_range,
                      latency_ms=a.radio_latency_ms, jitter_ms=a.radio_jitter_ms, loss=a.radio_loss,
                      bandwidth_bps=a.radio_bandwidth_bps, monitor_port=a.radio_monitor_port, seed=a.seed)
    try:
        radio = SwarmRadio(cfg, ReportedPositions(a.vehicles)).start()
    except ValueError as e:
        print(f"sitl_mock.radio: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"sitl_mock.radio: error: {e.strerror or e}", file=sys.stderr)
        return 1
    print(f"radio: {a.vehicles} modems on udp {a.bind}:{a.radio_base_port}+i (positions as broadcast)", flush=True)
    stop = {"flag": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(flag=True))
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    t_end = None if a.duration is None else time.monotonic() + a.duration
    while not stop["flag"] and (t_end is None or time.monotonic() < t_end):
        time.sleep(0.2)
    radio.stop()
    print(f"radio stopped: {radio.counters}", flush=True)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
