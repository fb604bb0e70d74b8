"""Fly missions with ``fleetctl run`` on a real PX4 SITL fleet, several runs each, and tabulate.

    python benchmarks/px4/fly.py missions/quickstart.yaml --vehicles 7 --tuning tuned --runs 3 \
        --out OUT [--first 0] [--stagger 3] [--force] [--duration S] [--run-arg=--formup=skip]
    python benchmarks/px4/fly.py MISSION ... --set flight.state_filter=raw --label raw   # a variant
    python benchmarks/px4/fly.py MISSION --mock --tuning tuned --runs 3 --out OUT   # the same on the mock
    python benchmarks/px4/fly.py --table OUT [OUT ...] [--json FILE]   # median [min, max] per mission and tuning

Boots ``--vehicles`` PX4 SIH instances one at a time (``<px4-sitl>/start 1 OUT/px4/iK K``,
``--stagger`` s apart: SIH seeds its noise with a constant, so instances booted at the same
moment share their noise and their estimate errors; booted apart they still carry one
realisation, each delayed by its boot offset, ``benchmarks/px4/shared_noise.py``; see
docs/px4_reference.md), waits until
every console says "Ready for takeoff", then flies each mission ``--runs`` times on the same
fleet (``fleetctl run MISSION --connect px4-sitl:N@14540+FIRST --out OUT/<mission>/rK --live
plain``; the runs arm at different moments, so each sees another noise realisation), and stops
the fleet. ``--mock`` flies the bundled mock instead (``fleetctl run`` without ``--connect``, the
mock's ``--estimator`` set to ``--tuning``, mock seed ``--seed-base`` (100) + run number, so the runs differ as PX4's
do and repeat per seed); its rows say ``tuning: mock-<tuning>``. ``--mock-spawn home`` spawns the
mock's vehicles all at one spot, as PX4 SITL boots them, so the take-off and form-up fly as on
PX4 (by default the mock spawns at the mission's positions and there is no form-up to fly); its
runs are labelled ``home-spawn`` unless ``--label`` says otherwise. ``--mock-shared KAPPA``
gives the mock's fleet that delayed shared realisation (``sitl_mock --estimator-shared``, delay
``--mock-stagger``, 3.3 s as measured for ``--stagger 3``). ``--set PATH=VALUE`` (repeatable; VALUE is YAML) flies a variant of each mission
(written to ``OUT/missions/``), e.g. the outer loop with one of its choices switched off.
Every run's summary.json stays in its directory; ``OUT/runs.jsonl`` gets one line
per run (the figures of :func:`figures`). ``--table`` prints the per-mission distributions; ``--json FILE``
also writes them (per mission and tuning, pooling the runs labelled ``--json-labels`` whose loop held ``--json-min-rate``: the runs,
their outcome classes and each figure's values), the reference the mock-vs-PX4 tests compare the mock with.

PX4 instances use fixed UDP ports and ``/tmp/px4-sock-<i>``: run this where nobody else uses
the instance range (or in a private network and mount namespace). Never imports sitl_mock.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PX4_SITL = Path(os.environ.get("FLEETCTL_PX4_SITL") or REPO.parent / "shared" / "px4-sitl")
TUNINGS = {
    "tuned": {"EKF2_ACC_NOISE": "1.0", "EKF2_GYR_NOISE": "0.09"},
    "px4-default": {},
}


def boot(n: int, first: int, tuning: str, workdir: Path, stagger: float, params: dict) -> list[Path]:
    """Start instances first..first+n-1 one at a time; returns their work directories."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_PARAM_")}
    for k, v in {**TUNINGS[tuning], **params}.items():
        env[f"PX4_PARAM_{k}"] = str(v)
    dirs = []
    for k in range(n):
        if k:
            time.sleep(stagger)
        d = workdir / f"i{first + k}"
        r = subprocess.run([str(PX4_SITL / "start"), "1", str(d), str(first + k)], env=env,
                           capture_output=True, text=True)
        if r.returncode != 0:
            stop(dirs)
            raise SystemExit(f"fly.py: start of instance {first + k} failed: {(r.stderr or r.stdout).strip()}")
        dirs.append(d)
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:
        if all("Ready for takeoff" in (d / str(first + k) / "out.log").read_text(errors="replace")
               for k, d in enumerate(dirs)):
            time.sleep(1.0)
            return dirs
        time.sleep(0.5)
    stop(dirs)
    raise SystemExit("fly.py: not every instance said 'Ready for takeoff' within 60 s")


def stop(dirs) -> None:
    for d in dirs:
        subprocess.run([str(PX4_SITL / "stop"), str(d)], capture_output=True)


TAIL_S = 5.0   # s: the spreads' "final" figure is their mean over the flight's last TAIL_S


def tail_velocity_spread(run_dir, last_s: float = TAIL_S):
    """Mean over the flight's last ``last_s`` of the velocity spread 2·max_i ‖v_i − v̄‖ of the
    loop's states (record.jsonl ticks, alive vehicles) [m/s], or None without ticks. A single
    final sample of a spread that swings by ±0.15 m/s with the estimates says little; its
    mean over the last seconds is what runs are compared on."""
    import numpy as np

    path = Path(run_dir) / "record.jsonl"
    if not path.exists():
        return None
    ticks = []
    with open(path) as f:
        for line in f:
            if '"kind":"tick"' in line.replace(" ", ""):
                r = json.loads(line)
                ticks.append((r["t"], r["v"], r.get("alive")))
    if not ticks:
        return None
    t_end = ticks[-1][0]
    vals = []
    for t, v, alive in ticks:
        if t >= t_end - last_s:
            v = np.asarray(v, float)
            if alive is not None:
                v = v[np.asarray(alive, bool)]
            v = v[np.all(np.isfinite(v), axis=1)]
            if len(v):
                vals.append(2.0 * float(np.max(np.linalg.norm(v - v.mean(axis=0), axis=1))))
    return float(np.mean(vals)) if vals else None


def figures(s: dict, run_dir=None) -> dict:
    """The per-run figures compared across runs (from summary.json, and record.jsonl in
    ``run_dir`` for the tail means)."""
    ideal = s.get("ideal") or {}
    fl = ideal.get("flown_vs_ideal") or {}
    return {
        "exit": s.get("exit"), "message": s.get("message"), "ended_by": s.get("ended_by"),
        "duration_s": s.get("duration_s"),
        "min_sep": s.get("min_physical_separation"),
        "min_sep_true": s.get("min_true_separation"),
        "edges_lost": s.get("edges_lost"), "connected": s.get("connected_throughout"),
        "v_spread": s.get("final_velocity_spread"), "p_spread": s.get("final_position_spread"),
        "v_spread_tail": tail_velocity_spread(run_dir) if run_dir is not None else None,
        "leader_v_err": s.get("leader_velocity_error_final"),
        "ideal_rms": ideal.get("distance_rms_m"), "ideal_final": ideal.get("distance_final_m"),
        "ideal_true_rms": ideal.get("true_distance_rms_m"),
        "ideal_min_sep": (fl.get("min_pair_distance") or {}).get("ideal"),
        "min_pair": s.get("min_pair_distance"),
        "ideal_edges_lost": (fl.get("edges_lost") or {}).get("ideal"),
        "ideal_connected": (fl.get("connected_throughout") or {}).get("ideal"),
        "ideal_v_spread": (fl.get("final_velocity_spread") or {}).get("ideal"),
        "ideal_p_spread": (fl.get("final_position_spread") or {}).get("ideal"),
        "ideal_leader_v_err": (fl.get("leader_velocity_error_final") or {}).get("ideal"),
        "rate_hz": (lambda lp: 1.0 / lp["period_s_mean"] if lp.get("period_s_mean") else None)(s.get("loop") or {}),
        "late_setpoints": (s.get("loop") or {}).get("late_setpoints"),
    }


def variant(path: str, sets: list, out: Path, label: str) -> str:
    """``path`` with the ``--set`` overrides applied, written under ``out/missions``."""
    if not sets:
        return path
    import yaml

    d = yaml.safe_load(Path(path).read_text())
    for item in sets:
        key, _, val = item.partition("=")
        node = d
        parts = key.split(".")
        for k in parts[:-1]:
            node = node.setdefault(k, {})
        node[parts[-1]] = yaml.safe_load(val)
    dst = out / "missions" / f"{Path(path).stem}{'-' + label if label else ''}.yaml"
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(yaml.safe_dump(d, sort_keys=False))
    return str(dst)


def home_spawn(mission: Path) -> str:
    """The mock's ``--spawn`` for every vehicle of ``mission`` at the mock's home: where every
    PX4 SITL instance boots (px4-sitl README), so the run takes off and forms up as on PX4."""
    import yaml

    n = int(yaml.safe_load(Path(mission).read_text())["agents"]["count"])
    return ";".join(["0,0,0"] * n)


def fly(args) -> int:
    if args.mock and args.mock_spawn == "home" and not args.label:
        args.label = "home-spawn"  # its own rows in --table
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    params = dict(p.split("=", 1) for p in args.param)
    dirs = [] if args.mock else boot(args.vehicles, args.first, args.tuning, out / "px4", args.stagger, params)
    tuning = f"mock-{args.tuning}" if args.mock else args.tuning
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        variants = [(args.label, list(args.set))]
        for v in args.variant:  # LABEL:PATH=VALUE;PATH=VALUE
            lab, _, rest = v.partition(":")
            variants.append((lab, [x for x in rest.split(";") if x] + list(args.set)))
        if args.variant and not args.label and not args.set:
            variants = variants[1:]
        for m0 in args.missions:
            name = Path(m0).stem
            for k in range(args.runs):
                for label, sets in variants:  # interleaved: the variants see the same machine load
                    m = variant(m0, sets, out, label)
                    sub = f"{name}{'-' + label if label else ''}"
                    rd = out / sub / f"r{k + 1}"
                    cmd = [sys.executable, "-m", "fleetctl", "run", str(m), "--out", str(rd), "--live", "plain",
                           "--wait", "60"]
                    if args.mock:
                        cmd += [f"--mock-arg={a}" for a in ("--estimator", args.tuning, "--seed", str(args.seed_base + k + 1))]
                        if args.mock_shared:
                            cmd += [f"--mock-arg={a}" for a in ("--estimator-shared", str(args.mock_shared),
                                                                 "--estimator-stagger", str(args.mock_stagger))]
                        if args.mock_spawn == "home":
                            cmd += ["--mock-arg=--spawn", f"--mock-arg={home_spawn(m)}"]
                        cmd.append("--no-figures")
                    else:
                        cmd += ["--connect", f"px4-sitl:{args.vehicles}@{14540 + args.first}"]
                    if args.force:
                        cmd.append("--force")
                    if args.duration:
                        cmd += ["--duration", str(args.duration)]
                    cmd += args.run_arg
                    t0 = time.monotonic()
                    r = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=REPO)
                    rd.parent.mkdir(parents=True, exist_ok=True)
                    (rd.parent / f"r{k + 1}.log").write_text(r.stdout + r.stderr)
                    try:
                        s = json.loads((rd / "summary.json").read_text())
                    except OSError:
                        s = {"exit": f"no summary (exit {r.returncode})", "message": (r.stderr or "").strip()[-300:]}
                    row = {"mission": name, "tuning": tuning, "run": k + 1, "rc": r.returncode,
                           "wall_s": round(time.monotonic() - t0, 1), "label": label, **figures(s, rd)}
                    with open(out / "runs.jsonl", "a") as f:
                        f.write(json.dumps(row) + "\n")
                    print(json.dumps(row), flush=True)
                    time.sleep(args.pause)
    finally:
        stop(dirs)
    return 0


def _dist(xs, fmt="{:.2f}"):
    xs = [x for x in xs if isinstance(x, (int, float)) and x is not None]
    if not xs:
        return "-"
    med = statistics.median(xs)
    if len(xs) == 1:
        return fmt.format(med)
    return f"{fmt.format(med)} [{fmt.format(min(xs))}, {fmt.format(max(xs))}]"


def outcome(r: dict) -> str:
    """A run's outcome class: ``clean`` (exit 0) or the kind of abort (``separation``,
    ``connectivity``, ``form-up``, ``lost``, ...), from its exit message."""
    if r.get("rc") == 0:
        return "clean"
    msg = (r.get("message") or "").lower()
    for kind in ("separation", "connectivity", "obstacle", "geofence", "input_bound", "form-up", "lost", "interrupted"):
        if kind in msg:
            return kind
    return "other"


FIGURES = ("min_sep", "min_sep_true", "edges_lost", "v_spread", "v_spread_tail", "p_spread", "leader_v_err", "ideal_min_sep",
           "ideal_edges_lost", "ideal_rms", "rate_hz")


def table(paths, json_out=None, json_labels=("",), json_min_rate=19.0) -> int:
    """Print the per-mission distributions of the runs in ``paths`` (their ``runs.jsonl``; a
    row's figures are re-read from its summary.json when it is there, so older rows get the
    newer figures). Mock runs can be tabulated too: a ``runs.jsonl`` whose rows name
    ``tuning: mock`` and the run directories (``OUT/<mission>/r<k>``)."""
    rows = []
    for p in paths:
        with open(Path(p) / "runs.jsonl") as f:
            for line in f:
                if not line.strip():
                    continue
                r = json.loads(line)
                sub = r["mission"] + ("-" + r["label"] if r.get("label") else "")
                sp = Path(p) / sub / f"r{r['run']}" / "summary.json"
                if sp.exists():
                    r.update(figures(json.loads(sp.read_text()), sp.parent))
                rows.append(r)
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["mission"], r["tuning"], r.get("label") or ""), []).append(r)
    print("| mission | on | variant | runs | exit 0 | min separation (m), flown / ideal | true min separation (m) "
          "| edges lost, flown / ideal | connected | final v spread (m/s), flown / ideal "
          "| final p spread (m), flown / ideal | leader v error (m/s), flown / ideal | distance to ideal RMS (m) "
          "| loop rate (Hz) | not exit 0 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (m, t, lab), g in sorted(groups.items()):
        ok = sum(1 for r in g if r["rc"] == 0)
        aborts = "; ".join(sorted({(r.get("message") or "")[:60] for r in g if r["rc"] != 0})) or "-"

        def pair(a, b, fmt="{:.2f}"):
            return f"{_dist([r.get(a) for r in g], fmt)} / {_dist([r.get(b) for r in g], fmt)}"

        print(f"| {m} | {t} | {lab or '-'} | {len(g)} | {ok} | {pair('min_sep', 'ideal_min_sep')} | "
              f"{_dist([r.get('min_sep_true') for r in g])} | {pair('edges_lost', 'ideal_edges_lost', '{:.0f}')} | "
              f"{sum(1 for r in g if r['connected'])}/{len(g)} | {pair('v_spread', 'ideal_v_spread')} | "
              f"{pair('p_spread', 'ideal_p_spread', '{:.1f}')} | {pair('leader_v_err', 'ideal_leader_v_err')} | "
              f"{_dist([r.get('ideal_rms') for r in g])} | {_dist([r.get('rate_hz') for r in g], '{:.1f}')} | {aborts} |")
    if json_out:
        ref, pooled = {}, {}
        for (m, t, lab), g in sorted(groups.items()):   # the runs of the loop as shipped, pooled per tuning
            if lab in json_labels:   # a run whose loop could not hold its rate measured the machine, not PX4
                pooled.setdefault((m, t), []).extend(r for r in g if (r.get("rate_hz") or 0) >= json_min_rate)
        for (m, t), g in sorted(pooled.items()):
            ref.setdefault(m, {})[t] = {
                "runs": len(g), "outcomes": [outcome(r) for r in g],
                **{k: [round(r[k], 4) if isinstance(r.get(k), float) else r.get(k) for r in g] for k in FIGURES}}
        lines = [f' "{m}": {{\n' + ",\n".join(f'  "{t}": {json.dumps(g, sort_keys=True)}' for t, g in d.items()) + "\n }"
                 for m, d in ref.items()]
        Path(json_out).write_text("{\n" + ",\n".join(lines) + "\n}\n")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("missions", nargs="*")
    ap.add_argument("--vehicles", "-n", type=int, default=7)
    ap.add_argument("--first", type=int, default=0, help="first PX4 instance (0-9)")
    ap.add_argument("--tuning", "-t", choices=sorted(TUNINGS), default="tuned")
    ap.add_argument("--runs", "-r", type=int, default=3)
    ap.add_argument("--out", "-o")
    ap.add_argument("--stagger", type=float, default=3.0, help="s between instance boots")
    ap.add_argument("--pause", type=float, default=2.0, help="s between runs")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--duration", type=float)
    ap.add_argument("--param", action="append", default=[], help="extra PX4 parameter NAME=VALUE at boot")
    ap.add_argument("--run-arg", action="append", default=[], help="extra fleetctl run argument")
    ap.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                    help="mission override, e.g. flight.state_filter=raw (YAML value)")
    ap.add_argument("--variant", action="append", default=[], metavar="LABEL:PATH=VALUE;...",
                    help="fly this variant too, interleaved run by run with the others")
    ap.add_argument("--label", default="", help="label of this batch in runs.jsonl (e.g. the loop variant)")
    ap.add_argument("--mock", action="store_true", help="fly the bundled mock (estimator = --tuning) instead of PX4")
    ap.add_argument("--mock-spawn", choices=("mission", "home"), default="mission",
                    help="with --mock: spawn at the mission's positions (fleetctl run's default) or all at "
                         "home, as PX4 SITL boots every instance, so the form-up flies as on PX4")
    ap.add_argument("--mock-shared", type=float, default=0.0, metavar="KAPPA",
                    help="with --mock: the fraction of the estimate errors' noise the fleet shares, as "
                         "PX4 SIH instances do (0.7 measured for this script's boots; default 0)")
    ap.add_argument("--mock-stagger", type=float, default=3.3, metavar="S",
                    help="with --mock-shared: vehicle i's delay on the shared noise (s; 3.3 measured "
                         "for --stagger 3)")
    ap.add_argument("--seed-base", type=int, default=100,
                    help="with --mock: run k (1-based) flies mock seed SEED_BASE + k (two batches side by side: "
                         "--seed-base 100 and 103 fly seeds 101-106)")
    ap.add_argument("--table", nargs="+", metavar="OUT", help="tabulate earlier OUT directories")
    ap.add_argument("--json", metavar="FILE", help="with --table: write the distributions as JSON too")
    ap.add_argument("--json-labels", nargs="+", default=[""], metavar="LABEL",
                    help="with --json: the labels of the runs that fly the loop as shipped (default: unlabelled)")
    ap.add_argument("--json-min-rate", type=float, default=19.0, metavar="HZ",
                    help="with --json: only runs whose outer loop held this mean rate (a starved loop measures the machine)")
    a = ap.parse_args(argv)
    if a.table:
        return table(a.table, a.json, tuple(a.json_labels), a.json_min_rate)
    if not a.missions or not a.out:
        ap.error("give MISSION(s) and --out (or --table OUT ...)")
    return fly(a)


if __name__ == "__main__":
    sys.exit(main())
