"""PARAM_VALUE output of one link: the paced PARAM_REQUEST_LIST stream and PARAM_SET echoes.

As PX4 (``mavlink_parameters.cpp``, ``mavlink_receiver.cpp``): each link answers a
PARAM_REQUEST_LIST on its own, first with ``_HASH_CHECK`` (type UINT32, index 65535, the CRC32
of the listed values, so a ground station can use a cached copy) and then every listed parameter
in index order; at most :data:`BURST` PARAM_VALUE go out per pass of PX4's receive loop, which
runs about every :data:`PERIOD_S` (its poll timeout is 10 ms and it sends when more than 10 ms
have passed: measured 20 per 18-19 ms median, 908 parameters in 0.88-0.90 s, on both links of PX4
SITL). A new request while a list is under way restarts it at index 0 without the hash; a
PARAM_SET of ``_HASH_CHECK`` (the ground station's "my cache matches") stops it when the vehicle's
MAV_HASH_CHK_EN is 1. After a PARAM_SET, PX4 sends the new value at once on the link it came
from, and again on every link ~5 ms later (``send_untransmitted``); here at the next telemetry
tick (10 ms at the default 100 Hz). Pacing is on the simulated clock, like all telemetry.
"""

from __future__ import annotations

import numpy as np

from ..autopilot.params import HASH_NAME, NO_INDEX, PARAM_UINT32
from .packer import layout

__all__ = ["ParamStreams", "BURST", "PERIOD_S", "param_value_records"]

#: PARAM_VALUE per vehicle per pass (PX4: ``max_num_to_send = 20`` for UDP)
BURST = 20
#: seconds between passes (PX4: 18-19 ms median measured)
PERIOD_S = 0.02
#: delay of the echo of a PARAM_SET on every link (PX4: 5 ms, ``_param_update_time + 5 ms``)
ECHO_DELAY_S = 0.005

_IDLE, _HASH = -1, -2


def param_value_records(names_s16: np.ndarray, bits: np.ndarray, types: np.ndarray, count,
                        index) -> np.ndarray:
    """PARAM_VALUE payloads (m,) with ``param_value`` holding the exact 4 bytes ``bits``
    (uint32, PX4's bytewise encoding: written as bytes, never through a float conversion)."""
    lay = layout("PARAM_VALUE")
    m = len(bits)
    rec = lay.empty(m)
    rec["param_id"] = names_s16
    rec["param_type"] = types
    rec["param_count"] = count
    rec["param_index"] = index
    off = lay.dtype.fields["param_value"][1]
    raw = rec.view(np.uint8).reshape(m, lay.dtype.itemsize)
    raw[:, off:off + 4] = np.asarray(bits, dtype="<u4").view(np.uint8).reshape(m, 4)
    return rec


class ParamStreams:
    """Parameter output of the n vehicles on one link.

    ``store`` (ParamStore), ``outbox`` (the link's Outbox); ``cursor`` (n,) int64: -1 idle,
    -2 hash next, k >= 0 next listed index; ``echo`` pending (due time, vehicle, row).
    """

    def __init__(self, n: int, store, outbox):
        self.n = n
        self.store = store
        self.outbox = outbox
        self.cursor = np.full(n, _IDLE, dtype=np.int64)
        self.active = 0
        self.next_t = -np.inf
        self.last_t = -np.inf
        self.echo: list[tuple[float, int, int]] = []
        self.sent = 0  # PARAM_VALUE sent by the list stream (for tests and benchmarks)

    # ------------------------------------------------------------------ requests
    def request_list(self, i: int) -> None:
        """PARAM_REQUEST_LIST from vehicle i's peer."""
        if self.cursor[i] == _IDLE:
            self.cursor[i] = _HASH
            self.active += 1
        else:
            self.cursor[i] = 0  # "a restart should skip the hash check on the ground"

    def stop(self, i: int) -> None:
        """PARAM_SET _HASH_CHECK: the peer has the list cached."""
        if self.cursor[i] != _IDLE:
            self.cursor[i] = _IDLE
            self.active -= 1

    def echo_later(self, i: int, row: int, t: float) -> None:
        self.echo.append((t + ECHO_DELAY_S, i, row))

    # ------------------------------------------------------------------ single messages
    def send_one(self, i: int, row: int) -> None:
        """PARAM_VALUE of vehicle i's parameter ``row`` now."""
        s = self.store
        t = s.table(i)
        rec = param_value_records(t.names_s16[row:row + 1], np.array([s.bits(i, row)]),
                                  t.types[row:row + 1], s.count(i), s.index(i, row))
        self.outbox.add(layout("PARAM_VALUE"), np.array([i], dtype=np.int64), rec)

    def send_hash(self, i: int) -> None:
        """The ``_HASH_CHECK`` pseudo parameter of vehicle i now."""
        rec = param_value_records(np.array([HASH_NAME.encode()], dtype="S16"),
                                  np.array([self.store.hash(i)]), np.array([PARAM_UINT32]),
                                  self.store.count(i), NO_INDEX)
        self.outbox.add(layout("PARAM_VALUE"), np.array([i], dtype=np.int64), rec)

    # ------------------------------------------------------------------ per tick
    def tick(self, t: float, muted: np.ndarray) -> None:
        """Send what is due at sim time t (muted vehicles send nothing and keep their place)."""
        if self.echo:
            due = [e for e in self.echo if e[0] <= t]
            if due:
                self.echo = [e for e in self.echo if e[0] > t]
                for _, i, row in due:
                    if not muted[i]:
                        self.send_one(i, row)
        if self.active == 0 or t + 1e-9 < self.next_t:
            return
        # one pass per PERIOD_S; a slower tick (net_hz < 50) sends the passes it spans at once
        gap = t - self.last_t
        passes = int(min(max(round(gap / PERIOD_S), 1), 10)) if gap < 0.25 else 1
        self.last_t, self.next_t = t, t + PERIOD_S
        cur = self.cursor
        act = np.flatnonzero((cur != _IDLE) & ~muted)
        if act.size == 0:
            return
        burst = BURST * passes
        budget = np.full(act.size, burst, dtype=np.int64)
        h = cur[act] == _HASH
        for j in np.flatnonzero(h).tolist():
            self.send_hash(int(act[j]))
            cur[act[j]] = 0
            budget[j] -= 1
        s = self.store
        lay = layout("PARAM_VALUE")
        counts = np.array([s.views[k].count if s.views[k] is not None else 0 for k in range(len(s.views))])
        kinds = s.kind[act]
        for slot in range(burst):
            go = (budget > slot) & (cur[act] >= 0)
            if not go.any():
                break
            for k in np.unique(kinds[go]).tolist():
                sel = go & (kinds == k)
                veh = act[sel]
                idx = cur[veh]
                rows, bits = s.batch(k, veh, idx)
                tbl = s.views[k].table
                rec = param_value_records(tbl.names_s16[rows], bits, tbl.types[rows], counts[k], idx)
                self.outbox.add(lay, veh, rec)
                self.sent += int(veh.size)
                nxt = idx + 1
                done = nxt >= counts[k]
                nxt[done] = _IDLE
                cur[veh] = nxt
                self.active -= int(done.sum())
