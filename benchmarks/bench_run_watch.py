"""What watching costs the outer loop: ``fleetctl run`` with and without ``--mirror`` and
``--foxglove``, mock on the same machine, the modes of each size flown one after the other
(interleaved when ``--repeat`` > 1, so machine load hits them alike).

For each size N and mode (``plain``; ``mirror``: every packet to a UDP ground station on
127.0.0.1 that counts what it receives; ``foxglove``: the live server with a WebSocket client
subscribed to every channel, the worst case; ``both``), the grid flocking mission of
``bench_run_fleet.py`` is flown for ``--duration`` seconds and its loop statistics are read from
summary.json: tick latency (wake-up to last setpoint: drain, in which the mirror copies what
arrived, state, law, setpoints, which the mirror copies too), tick work p99 (to the end of the
decisions, before the observers' idle work), period jitter, and what the watchers got.

    python benchmarks/bench_run_watch.py --sizes 20,100 --duration 15 [--repeat 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import threading
import time


sys.path.insert(0, os.path.dirname(__file__))
from bench_run_fleet import grid_mission  # noqa: E402

from fleetctl.mission import mission_from_dict  # noqa: E402
from fleetctl.runtime.flight import RunOptions, run_mission  # noqa: E402


class UdpSink(threading.Thread):
    """A ground station that only counts: datagrams and bytes received on 127.0.0.1:port."""

    def __init__(self):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.datagrams = self.bytes = 0
        self.halt = threading.Event()

    def run(self):
        while not self.halt.is_set():
            try:
                d = self.sock.recv(65535)
            except socket.timeout:
                continue
            self.datagrams += 1
            self.bytes += len(d)

    def stop(self):
        self.halt.set()
        self.join(2)
        self.sock.close()


class WsAll(threading.Thread):
    """A Foxglove client subscribed to every channel; counts messages."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port = port
        self.messages = 0
        self.halt = threading.Event()

    def run(self):
        from websockets.sync.client import connect

        while not self.halt.is_set():
            try:
                with connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=2) as ws:
                    next_id = 1
                    while not self.halt.is_set():
                        try:
                            m = ws.recv(timeout=0.2)
                        except TimeoutError:
                            continue
                        if isinstance(m, str):
                            d = json.loads(m)
                            if d.get("op") == "advertise":
                                subs = [{"id": next_id + k, "channelId": c["id"]} for k, c in enumerate(d["channels"])]
                                next_id += len(subs)
                                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        else:
                            self.messages += 1
                return
            except (OSError, TimeoutError):
                time.sleep(0.2)
            except Exception:
                return

    def stop(self):
        self.halt.set()
        self.join(3)


def free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def one(n: int, duration: float, mode: str) -> dict:
    m = mission_from_dict(grid_mission(n, duration), source=f"<bench {n}>")
    out = tempfile.mkdtemp(prefix=f"bench_watch_{n}_{mode}_")
    sink = ws = None
    mirror, fox = [], None
    if mode in ("mirror", "both"):
        sink = UdpSink()
        sink.start()
        mirror = [f"udpout://127.0.0.1:{sink.port}"]
    if mode in ("foxglove", "both"):
        port = free_tcp_port()
        fox = ("127.0.0.1", port)
        ws = WsAll(port)
        ws.start()
    opts = RunOptions(out=out, live="off", force=True, wait_s=60, takeoff_timeout_s=90, land_timeout_s=45,
                      mirror=mirror, foxglove=fox, figures=False)
    t0 = time.monotonic()
    try:
        res = run_mission(m, opts)
    except Exception as e:  # e.g. a loaded machine's mock too slow to confirm OFFBOARD: a result too
        print(f"  N={n} {mode}: {type(e).__name__}: {str(e)[:160]}", flush=True)
        return {"n": n, "mode": mode, "exit": "error", "rate_hz": float("nan"), "jitter_ms": float("nan"),
                "tick_p50_ms": float("nan"), "tick_p99_ms": float("nan"), "work_p99_ms": float("nan"),
                "load": os.getloadavg()[0], "error": str(e)[:300]}
    finally:
        for t in (sink, ws):
            if t is not None:
                t.stop()
    s = res.summary
    lp = s["loop"]
    row = {"n": n, "mode": mode, "exit": res.exit, "ticks": lp["ticks"],
           "rate_hz": 1.0 / lp["period_s_mean"] if lp["period_s_mean"] else float("nan"),
           "jitter_ms": 1e3 * (lp["period_s_std"] or float("nan")),
           "tick_p50_ms": lp["tick_latency_ms_p50"], "tick_p99_ms": lp["tick_latency_ms_p99"],
           "work_p99_ms": lp.get("tick_work_ms_p99"), "late_setpoints": lp["late_setpoints"],
           "phase_ms_mean": lp.get("phase_ms_mean"), "wall_s": round(time.monotonic() - t0, 1),
           "load": os.getloadavg()[0]}
    if sink is not None:
        row.update(gcs_datagrams=sink.datagrams, gcs_bytes=sink.bytes, mirror_packets=s["mirror"][0]["tx_packets"])
    if ws is not None:
        row.update(ws_messages=ws.messages, published=s["foxglove"]["published_ticks"],
                   skipped=s["foxglove"]["skipped_ticks"], publish_ms_mean=s["foxglove"]["publish_ms_mean"])
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="20,100")
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--modes", default="plain,mirror,foxglove,both")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = []
    print(f"{os.cpu_count()} cpus, load {os.getloadavg()}")
    print(f"{'N':>4} {'mode':>8} {'exit':>8} {'Hz':>6} {'jit ms':>7} {'p50 ms':>7} {'p99 ms':>7} {'work99':>7} {'load':>5}  watchers")
    for n in [int(x) for x in a.sizes.split(",") if x]:
        for _rep in range(a.repeat):
            for mode in a.modes.split(","):
                r = one(n, a.duration, mode)
                rows.append(r)
                w = {k: r[k] for k in ("gcs_datagrams", "mirror_packets", "ws_messages", "published", "skipped",
                                       "publish_ms_mean") if k in r}
                print(f"{n:>4} {mode:>8} {r['exit']:>8} {r['rate_hz']:6.2f} {r['jitter_ms']:7.2f} {r['tick_p50_ms']:7.2f} "
                      f"{r['tick_p99_ms']:7.2f} {r['work_p99_ms'] or float('nan'):7.2f} {r['load']:5.1f}  {w}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
