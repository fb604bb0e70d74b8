"""Small helpers for tests that talk to a mock over real UDP: a pymavlink ground station.

```python
gs = GroundStation(cfg.api_port(0))      # listens like MAVSDK's udpin://127.0.0.1:<port>
gs.wait_heartbeat()
ack = gs.command(400, 1)                  # ARM -> COMMAND_ACK message
```
Pure pymavlink; knows nothing of the mock's internals.
"""

from __future__ import annotations

import collections
import math
import os
import socket
import threading
import time

from pymavlink import mavutil

__all__ = ["GroundStation"]

NAN = float("nan")


class GroundStation:
    """A pymavlink peer bound on ``127.0.0.1:port`` (the vehicle sends there first).

    ``sysid``/``compid``: our own ids (MAVSDK uses 245/190). ``target``: the vehicle's sysid.
    With ``signing_key`` everything we send is signed (link id 0).
    """

    def __init__(self, port: int, target: int = 1, sysid: int = 245, compid: int = 190,
                 signing_key: bytes | None = None):
        os.environ["MAVLINK20"] = "1"  # MAVLink 2 dialect from the start (signing needs it)
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="common")
        try:
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        except OSError:
            pass
        self.target = target
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.mav = self.conn.mav
        # a reader thread drains the socket continuously, so nothing is lost while a test waits
        self._q: collections.deque = collections.deque(maxlen=200000)
        self._cv = threading.Condition()
        self._lock = threading.Lock()  # pymavlink's parser is not thread-safe: one reader
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._reader, daemon=True)
        self._th.start()

    def _reader(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.1)
            except Exception:  # socket closed under us, or undecodable bytes: keep going
                if self._stop.is_set():
                    return
                continue
            if m is None:
                continue
            with self._cv:
                self._q.append(m)
                self._cv.notify_all()

    def drain(self) -> None:
        """Forget everything received so far."""
        with self._cv:
            self._q.clear()

    def hello(self, vehicle_port: int) -> None:
        """Speak first to the vehicle's local port (a HEARTBEAT, as MAVSDK sends at 1 Hz), so it
        answers here again (PX4 answers the address its peer last spoke from)."""
        hb = self.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(self.mav)  # GCS, invalid autopilot
        addr = ("127.0.0.1", vehicle_port)
        self.conn.port.sendto(hb, addr)

    def close(self) -> None:
        self._stop.set()
        self._th.join(1.0)
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def recv(self, type=None, timeout: float = 5.0, cond=None):
        """Next received message of ``type`` (name or list) from the target satisfying
        ``cond(msg)`` (messages before it are consumed), or None after ``timeout`` s."""
        types = None if type is None else ({type} if isinstance(type, str) else set(type))
        end = time.monotonic() + timeout
        with self._cv:
            while True:
                while self._q:
                    m = self._q.popleft()
                    if m.get_srcSystem() != self.target:
                        continue
                    if types is not None and m.get_type() not in types:
                        continue
                    if cond is None or cond(m):
                        return m
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(min(left, 0.1))

    def wait_heartbeat(self, timeout: float = 10.0):
        return self.recv("HEARTBEAT", timeout)

    def command(self, command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, p5=0.0, p6=0.0, p7=0.0,
                timeout: float = 3.0, retries: int = 3):
        """COMMAND_LONG with MAVSDK-like retries; returns the matching COMMAND_ACK or None."""
        for _ in range(retries):
            self.mav.command_long_send(self.target, 1, command, 0, p1, p2, p3, p4, p5, p6, p7)
            ack = self.recv("COMMAND_ACK", timeout / retries, cond=lambda m: m.command == command)
            if ack is not None:
                return ack
        return None

    def set_mode(self, main: int, sub: int = 0):
        return self.command(176, 1, main, sub)

    def velocity_ned(self, vn: float, ve: float, vd: float, yaw: float = NAN, frame: int = 1):
        """SET_POSITION_TARGET_LOCAL_NED velocity-only (type_mask 3527 with yaw, 2503 as MAVSDK)."""
        mask = 2503 if not math.isnan(yaw) else 3527
        self.mav.set_position_target_local_ned_send(0, self.target, 1, frame, mask, NAN, NAN, NAN,
                                                    vn, ve, vd, NAN, NAN, NAN,
                                                    0.0 if math.isnan(yaw) else yaw, 0.0)

    def accel_ned(self, an: float, ae: float, ad: float):
        """Acceleration-only setpoint (type_mask 3135, as MAVSDK)."""
        self.mav.set_position_target_local_ned_send(0, self.target, 1, 1, 3135, NAN, NAN, NAN,
                                                    NAN, NAN, NAN, an, ae, ad, 0.0, 0.0)

    def position_ned(self, n: float, e: float, d: float, yaw: float = 0.0):
        """Position-only setpoint (type_mask 2552, as MAVSDK)."""
        self.mav.set_position_target_local_ned_send(0, self.target, 1, 1, 2552, n, e, d,
                                                    NAN, NAN, NAN, NAN, NAN, NAN, yaw, 0.0)
