"""How each vehicle's reported altitude behaves while fleetctl's outer loop holds it, from run tlogs.

    python benchmarks/px4/cruise_vertical.py OUT [OUT ...]       # fly.py OUT (or OUT/MISSION) directories
    python benchmarks/px4/cruise_vertical.py --skip 5 RUN_DIR ...   # or single run directories
    python benchmarks/px4/cruise_vertical.py OUT1 OUT2 OUT3 --names quickstart quickstart patrol_6 \
        --json tests/data/px4_cruise_vertical.json         # pooled per name, as the mock test reads it

In a 2-D mission fleetctl holds each vehicle's altitude with a P loop on the reported altitude
(vertical velocity setpoints, ``fleetctl/runtime/shaping.py``), so how the reported altitude moves
other than by the reported vertical velocity (p̂ − ∫v̂ over 1 s, the estimate's inconsistency)
is what that loop chases, and what a neighbour's 3-D separation sees. Per run directory (its
``flight.tlog``), over the outer loop's velocity-setpoint phase minus its first ``--skip`` s, per
vehicle (the tlog read by fleetctl's own TlogReader): RMS of (LOCAL_POSITION_NED.vz − the vz setpoint fleetctl sent), RMS of vz, SD of the
reported altitude about its mean, and RMS of p̂_z − ∫v̂_z over 1 s; printed as the mean over
vehicles and runs per OUT directory (and per run with ``--runs``). Never imports sitl_mock.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from fleetctl.logs.tlog_reader import TlogReader

IGNORE_POS_XY = 1 | 2          # MAV_POSITION_TARGET_TYPEMASK: x, y ignored (a velocity setpoint)
GRID_S = 0.05


def run_figures(tlog: Path, skip_s: float = 5.0) -> list[dict]:
    """Per vehicle (sysid order) of one run: ``track`` RMS(vz − vz_sp) [m/s], ``vz`` RMS vz
    [m/s], ``alt_sd`` SD of −z [m], ``incons_1s`` RMS of Δz − ∫vz over 1 s [m]."""
    wanted = ("LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED")
    got: dict[str, list] = {k: [] for k in wanted}
    for b in TlogReader(tlog, messages=wanted).batches():
        for k in wanted:
            if k in b.messages:   # a chunk holds only the messages it has
                got[k].append(b.messages[k])
    if not all(got.values()):
        return []
    lp, st = (np.concatenate(got[k]) for k in wanted)
    st = st[(st["type_mask"] & IGNORE_POS_XY) == IGNORE_POS_XY]
    lpos = {int(s): np.stack([lp["t"], lp["z"], lp["vz"]], 1)[lp["sysid"] == s] for s in np.unique(lp["sysid"])}
    sp = {int(s): np.stack([st["t"], st["vz"]], 1)[st["target_system"] == s] for s in np.unique(st["target_system"])}
    out = []
    for s in sorted(set(lpos) & set(sp)):
        L, S = lpos[s].astype(float), sp[s].astype(float)
        t0, t1 = S[0, 0] + skip_s, S[-1, 0]
        if t1 - t0 < 5.0:
            continue
        tg = np.arange(t0, t1, GRID_S)
        z = np.interp(tg, L[:, 0], L[:, 1])
        vz = np.interp(tg, L[:, 0], L[:, 2])
        vsp = np.interp(tg, S[:, 0], S[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (vz[1:] + vz[:-1]) * GRID_S)])
        k = int(round(1.0 / GRID_S))
        inc = (z[k:] - z[:-k]) - (cum[k:] - cum[:-k])
        out.append({"sysid": s, "track": float(np.sqrt(np.mean((vz - vsp) ** 2))),
                    "vz": float(np.sqrt(np.mean(vz ** 2))), "alt_sd": float(np.std(z)),
                    "incons_1s": float(np.sqrt(np.mean(inc ** 2)))})
    return out


def _runs(path: Path) -> list[Path]:
    if (path / "flight.tlog").exists():
        return [path]
    return sorted(p.parent for p in [*path.glob("r*/flight.tlog"), *path.glob("*/r*/flight.tlog")])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--skip", type=float, default=5.0, help="s of the loop's start left out")
    ap.add_argument("--runs", action="store_true", help="print every run too")
    ap.add_argument("--names", nargs="+", help="a name per directory: --json pools the directories of a name")
    ap.add_argument("--json", type=Path, help="write the figures per name (mean over vehicles and runs) here")
    a = ap.parse_args(argv)
    if a.names and len(a.names) != len(a.dirs):
        print(f"cruise_vertical: {len(a.names)} names for {len(a.dirs)} directories", file=sys.stderr)
        return 2
    pooled: dict[str, dict] = {}
    keys = ("track", "vz", "alt_sd", "incons_1s")
    print("| runs | vehicles | RMS(vz - vz_sp) (m/s) | RMS vz (m/s) | altitude SD (m) | p̂ - ∫v̂ over 1 s, vertical (m) |")
    print("|---|---|---|---|---|---|")
    for i, d in enumerate(a.dirs):
        runs = _runs(d)
        if not runs:
            print(f"cruise_vertical: no run with a flight.tlog under {d}", file=sys.stderr)
            return 2
        rows = []
        for r in runs:
            f = run_figures(r / "flight.tlog", a.skip)
            rows += f
            if a.runs and f:
                print(f"| {r} | {len(f)} | " + " | ".join(f"{np.mean([x[k] for x in f]):.3f}" for k in keys) + " |")
        print(f"| {d} ({len(runs)}) | {len(rows)} | " + " | ".join(f"{np.mean([x[k] for x in rows]):.3f}" for k in keys) + " |")
        g = pooled.setdefault(a.names[i] if a.names else d.name, {"rows": [], "runs": 0, "sources": []})
        g["rows"] += rows
        g["runs"] += len(runs)
        g["sources"].append(str(d))
    if a.json:
        out = {name: {"runs": g["runs"], "vehicles": len(g["rows"]), "sources": g["sources"],
                      **{k: round(float(np.mean([x[k] for x in g["rows"]])), 4) for k in keys}}
               for name, g in pooled.items()}
        a.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
