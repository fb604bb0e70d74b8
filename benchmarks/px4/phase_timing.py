"""How long take-off and landing take per vehicle, from run tlogs (PX4 SITL or the mock alike).

    python benchmarks/px4/phase_timing.py RUN_DIR [RUN_DIR ...]     # fleetctl run --out directories
    python benchmarks/px4/phase_timing.py --runs RUN_DIR ...         # every vehicle too

fleetctl's take-off sends NAV_TAKEOFF (22) and its landing NAV_LAND (21) per vehicle, and the
tlog keeps both beside what the vehicle reported. Per vehicle, timed from the first NAV_TAKEOFF
sent to it: ``liftoff`` the first LOCAL_POSITION_NED climbing at more than 0.3 m/s (not a
height threshold: PX4's altitude estimate creeps by 0.1-0.3 m on the ground while it spools up),
and ``climb`` its largest reported climb rate; from the first NAV_LAND: ``descent`` the largest
reported descent rate, ``on_ground`` the first EXTENDED_SYS_STATE landed_state ON_GROUND (PX4's
land detector) and ``disarmed`` the first disarmed HEARTBEAT. Printed as min-max over the
vehicles of each run directory. The tlog is read by fleetctl's TlogReader; never imports
sitl_mock.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fleetctl.logs.tlog_reader import TlogReader

NAV_TAKEOFF, NAV_LAND = 22, 21
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_LANDED_STATE_ON_GROUND = 1
MAV_TYPE_GCS = 6
LIFTOFF_RATE = 0.3   # m/s
FIELDS = ("liftoff", "climb", "descent", "on_ground", "disarmed")


def vehicle_timing(tlog: Path) -> list[dict]:
    """Per vehicle (sysid order): ``liftoff``, ``on_ground``, ``disarmed`` [s after the command;
    NaN when not seen], ``climb``, ``descent`` [m/s]."""
    wanted = ("LOCAL_POSITION_NED", "COMMAND_LONG", "HEARTBEAT", "EXTENDED_SYS_STATE")
    got: dict[str, list] = {k: [] for k in wanted}
    for b in TlogReader(tlog, messages=wanted).batches():
        for k in wanted:
            if k in b.messages:   # a chunk holds only the messages it has
                got[k].append(b.messages[k])
    if not (got["LOCAL_POSITION_NED"] and got["COMMAND_LONG"]):
        return []
    lp, cmd = np.concatenate(got["LOCAL_POSITION_NED"]), np.concatenate(got["COMMAND_LONG"])
    hb = np.concatenate(got["HEARTBEAT"]) if got["HEARTBEAT"] else None
    es = np.concatenate(got["EXTENDED_SYS_STATE"]) if got["EXTENDED_SYS_STATE"] else None
    out = []
    for s in sorted(int(x) for x in np.unique(lp["sysid"])):
        tk = cmd["t"][(cmd["target_system"] == s) & (cmd["command"] == NAV_TAKEOFF)]
        ld = cmd["t"][(cmd["target_system"] == s) & (cmd["command"] == NAV_LAND)]
        mine = lp[lp["sysid"] == s]
        t, vup = mine["t"], -mine["vz"].astype(float)
        row = {"sysid": s, **{k: float("nan") for k in FIELDS}}
        if len(tk):
            t0 = tk.min()
            after = (t >= t0) & (t < t0 + 60.0)
            if after.any():
                up = np.nonzero(after & (vup > LIFTOFF_RATE))[0]
                row["liftoff"] = float(t[up[0]] - t0) if len(up) else float("nan")
                row["climb"] = float(vup[after].max())
        if len(ld):
            t1 = ld.min()
            after = t >= t1
            if after.any():
                row["descent"] = float(-vup[after].min())
            if es is not None:
                g = es[(es["sysid"] == s) & (es["t"] > t1) & (es["landed_state"] == MAV_LANDED_STATE_ON_GROUND)]
                row["on_ground"] = float(g["t"].min() - t1) if len(g) else float("nan")
            if hb is not None:
                h = hb[(hb["sysid"] == s) & (hb["type"] != MAV_TYPE_GCS) & (hb["t"] > t1)
                       & ((hb["base_mode"] & MAV_MODE_FLAG_SAFETY_ARMED) == 0)]
                row["disarmed"] = float(h["t"].min() - t1) if len(h) else float("nan")
        out.append(row)
    return out


def _fmt(xs) -> str:
    xs = np.asarray([x for x in xs if np.isfinite(x)])
    return "-" if not len(xs) else f"{xs.min():.2f}" if xs.min() == xs.max() else f"{xs.min():.2f}-{xs.max():.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--runs", action="store_true", help="print every vehicle too")
    a = ap.parse_args(argv)
    print("| run | vehicles | liftoff after NAV_TAKEOFF (s) | max climb (m/s) | max descent (m/s) "
          "| ON_GROUND after NAV_LAND (s) | disarmed after NAV_LAND (s) |")
    print("|---|---|---|---|---|---|---|")
    for d in a.dirs:
        tlog = d / "flight.tlog" if d.is_dir() else d
        if not tlog.exists():
            print(f"phase_timing: {tlog}: no such tlog", file=sys.stderr)
            return 2
        rows = vehicle_timing(tlog)
        if a.runs:
            for r in rows:
                print(f"| {d} v{r['sysid']} | 1 | " + " | ".join(_fmt([r[k]]) for k in FIELDS) + " |")
        print(f"| {d} | {len(rows)} | " + " | ".join(_fmt([r[k] for r in rows]) for k in FIELDS) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
