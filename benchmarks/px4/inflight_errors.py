"""The autopilot's estimate error *in closed-loop flight*, from ``fleetctl run`` records with truth.

PX4 SIH streams its ground truth when asked (HIL_STATE_QUATERNION), and so does the bundled mock;
``fleetctl run`` records it beside the telemetry in every tick of ``record.jsonl`` (``p_true``,
``v_true`` next to ``p_raw``, ``v_raw`` and the state filter's ``p``, ``v``). This measures, per
run and horizontal axis (mission ENU: east, north), over the law's phase after its first 3 s:

- ``e_v``: RMS of the telemetry's velocity error (estimate − truth) [m/s], and the state
  filter's (``v`` − truth);
- ``int10``: RMS of the velocity error integrated over 10 s [m], the drift a vehicle makes that
  its own estimate does not show (its loop holds the estimate); split into the fleet's common
  part (the mean over the vehicles: moves the flock, not its shape) and each vehicle's
  differential part (moves vehicles against each other: what a flock's shape takes up);
- the true minimum separation of the run.

    python benchmarks/px4/inflight_errors.py --px4 OUT/leader_flock_5-ship/r* --mock OUT2/leader_flock_5/r*

prints one row per run and a median [min, max] summary per group. Any number of groups:
``--group LABEL DIR ...`` (``--px4`` / ``--mock`` are shorthands).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

KEYS = ("v", "v_raw", "v_true", "p_true")
T_START = 3.0   # s into the law's phase
TICK = 0.05     # s (20 Hz; the integrals use the recorded tick times)


def load(run: Path) -> dict | None:
    """The ticks of ``run/record.jsonl`` that carry truth: t (T,), v, v_raw, v_true, p_true (T, N, 2)."""
    rows = {k: [] for k in ("t", *KEYS)}
    with open(run / "record.jsonl") as f:
        for line in f:
            try:
                o = json.loads(line)
            except json.JSONDecodeError:
                continue
            if o.get("kind") != "tick" or o.get("v_true") is None:
                continue
            rows["t"].append(o["t"])
            for k in KEYS:
                rows[k].append(o.get(k) if o.get(k) is not None else o.get(k.replace("_raw", "")))
    if len(rows["t"]) < 400:
        return None
    out = {k: np.array(v, dtype=float) for k, v in rows.items()}
    m = out["t"] >= T_START
    return {k: v[m] for k, v in out.items()}


def integrated(e: np.ndarray, t: np.ndarray, window: float = 10.0) -> np.ndarray:
    """RMS over times and vehicles of ∫ e over ``window`` s, per axis: e (T, N, 2) -> (2,)."""
    dt = np.diff(t, prepend=t[0])[:, None, None]
    cum = np.cumsum(np.nan_to_num(e) * dt, axis=0)
    k = max(int(round(window / float(np.median(np.diff(t))))), 1)
    d = cum[k:] - cum[:-k]
    return np.sqrt(np.mean(d ** 2, axis=(0, 1)))


def figures(run: Path) -> dict | None:
    r = load(run)
    if r is None:
        return None
    t = r["t"]
    e = r["v_raw"] - r["v_true"]
    com = np.nanmean(e, axis=1, keepdims=True)
    n = r["p_true"].shape[1]
    d = np.linalg.norm(r["p_true"][:, :, None] - r["p_true"][:, None, :], axis=-1)
    d[:, range(n), range(n)] = np.inf
    rms = lambda x: np.sqrt(np.nanmean(x ** 2, axis=(0, 1)))  # noqa: E731
    return {"e_v": rms(e), "e_v_filter": rms(r["v"] - r["v_true"]), "int10": integrated(e, t),
            "int10_common": integrated(np.broadcast_to(com, e.shape), t), "int10_diff": integrated(e - com, t),
            "min_true": float(np.nanmin(d))}


def _dist(xs):
    return f"{statistics.median(xs):.2f} [{min(xs):.2f}, {max(xs):.2f}]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--group", nargs="+", action="append", default=[], metavar=("LABEL", "DIR"))
    ap.add_argument("--px4", nargs="+", default=[])
    ap.add_argument("--mock", nargs="+", default=[])
    a = ap.parse_args(argv)
    groups = [("PX4 SIH", a.px4)] * bool(a.px4) + [("mock", a.mock)] * bool(a.mock) + [(g[0], g[1:]) for g in a.group]
    if not groups:
        ap.error("no runs: give --px4 DIR ..., --mock DIR ... or --group LABEL DIR ...")
    summary = []
    for label, dirs in groups:
        rows = [(d, figures(Path(d))) for d in dirs]
        rows = [(d, f) for d, f in rows if f is not None]
        for d, f in rows:
            print(f"{label:10s} {d}: e_v E/N {f['e_v'][0]:.3f}/{f['e_v'][1]:.3f} m/s, filter {f['e_v_filter'][0]:.3f}/"
                  f"{f['e_v_filter'][1]:.3f}; int10 E {f['int10'][0]:.2f} (common {f['int10_common'][0]:.2f}, "
                  f"differential {f['int10_diff'][0]:.2f}), N {f['int10'][1]:.2f} m; true min separation {f['min_true']:.2f} m")
        if rows:
            summary.append((label, len(rows), {k: [f[k] for _, f in rows] for k in rows[0][1]}))
    print()
    print("| runs | n | e_v east (m/s) | filter e_v east (m/s) | int10 east (m) | common | differential | int10 north (m) | true min separation (m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, n, g in summary:
        E = lambda k: _dist([float(x[0]) for x in g[k]])  # noqa: E731
        print(f"| {label} | {n} | {E('e_v')} | {E('e_v_filter')} | {E('int10')} | {E('int10_common')} | "
              f"{E('int10_diff')} | {_dist([float(x[1]) for x in g['int10']])} | {_dist(g['min_true'])} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
