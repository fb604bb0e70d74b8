"""Campaign report: guarantee rates per parameter value, distributions of minimum separation and
convergence time, and the worst trials with what is needed to rerun each alone."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import yaml

GUARANTEES = ("no_collision", "no_edge_lost", "bounds_respected", "alignment_reached")


def _col(table: pa.Table, name: str) -> list:
    return table.column(name).to_pylist() if name in table.column_names else [None] * table.num_rows


def _rate(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return (sum(bool(v) for v in vals) / len(vals)) if vals else None


def _median(values: list) -> float | None:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.median(vals)) if vals else None


def guarantees(table: pa.Table) -> tuple[str, ...]:
    """The guarantee columns of this campaign: GUARANTEES, plus ``goal_reached`` when the
    mission has a goal."""
    has_goal = any(x is not None for x in _col(table, "goal_reached"))
    return GUARANTEES + (("goal_reached",) if has_goal else ())


def summarize(table: pa.Table, manifest: dict, worst: int = 5) -> dict:
    """Rates and distributions as a JSON-able dict."""
    gs = guarantees(table)
    n = table.num_rows
    errors = _col(table, "error")
    ok = [e is None for e in errors]
    overall = {g: _rate([v for v, k in zip(_col(table, g), ok) if k]) for g in gs}
    by_param = []
    for v in manifest["varies"]:
        col = _col(table, f"param.{v['path']}")
        for value in v["values"]:
            idx = [k for k, x in enumerate(col) if x == value and ok[k]]
            entry = {"path": v["path"], "value": value, "trials": len(idx)}
            for g in gs:
                gv = _col(table, g)
                entry[g] = _rate([gv[k] for k in idx])
            mpd = _col(table, "min_pair_distance")
            ct = _col(table, "convergence_time_s")
            entry["min_pair_distance_median"] = _median([mpd[k] for k in idx])
            entry["convergence_time_median_s"] = _median([ct[k] for k in idx])
            if "goal_reached" in gs:
                gt = _col(table, "goal_time_s")
                entry["goal_time_median_s"] = _median([gt[k] for k in idx])
            by_param.append(entry)
    # worst: failures first, then smallest min pair distance
    mpd = _col(table, "min_pair_distance")
    trials = _col(table, "trial")
    seeds = _col(table, "seed")
    gcols = {g: _col(table, g) for g in gs}  # once: per row it made the report O(trials²)
    score = []
    for k in range(n):
        fails = sum(1 for g in gs if gcols[g][k] is False) + (0 if ok[k] else 10)
        score.append((-fails, mpd[k] if mpd[k] is not None else -1.0, trials[k]))
    order = sorted(range(n), key=lambda k: score[k])[:worst]
    params_cols = [c for c in table.column_names if c.startswith("param.")]
    worst_rows = []
    for k in order:
        w = {"trial": trials[k], "seed": seeds[k], "error": errors[k],
             "min_pair_distance": mpd[k],
             "params": {c[6:]: table.column(c)[k].as_py() for c in params_cols}}
        for g in gs:
            w[g] = gcols[g][k]
        worst_rows.append(w)
    ct = [x for x in _col(table, "convergence_time_s") if x is not None]
    goal = {}
    if "goal_reached" in gs:
        gt = _col(table, "goal_time_s")
        goal = {"goal_time_s": _dist([x for x, k in zip(gt, ok) if k and x is not None]),
                "goal_never_reached": sum(1 for x, k in zip(_col(table, "goal_reached"), ok) if k and x is False)}
    return {
        "trials": n,
        "guarantees": list(gs),
        "errors": sum(1 for e in errors if e is not None),
        "redraws_total": int(sum(x - 1 for x in _col(table, "n_draws") if x)),
        "overall": overall,
        "by_param": by_param,
        "min_pair_distance": _dist([x for x in mpd if x is not None]),
        "convergence_time_s": _dist(ct),
        "never_converged": sum(1 for x in _col(table, "convergence_time_s") if x is None),
        **goal,
        "worst": worst_rows,
    }


def _dist(vals: list) -> dict:
    if not vals:
        return {"n": 0}
    a = np.asarray(vals, dtype=float)
    return {"n": int(a.size), "min": float(a.min()), "p5": float(np.percentile(a, 5)),
            "median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def write_worst_missions(out: Path, manifest: dict, report: dict) -> list[tuple[Path, int]]:
    """For each worst trial, a mission file with its varied parameters applied, so it reruns
    alone with ``fleetctl sim FILE --seed SEED``. Returns (path, seed) pairs."""
    from fleetctl.mission import mission_from_dict

    base = mission_from_dict(manifest["mission"], source=manifest.get("mission_path", "<campaign>"))
    wdir = out / "worst"
    wdir.mkdir(parents=True, exist_ok=True)
    made = []
    for w in report["worst"]:
        m = base.with_overrides(w["params"]) if w["params"] else base
        path = wdir / f"trial_{w['trial']:06d}.yaml"
        data = m.to_dict()
        data["name"] = f"{data['name']}_trial{w['trial']}"
        path.write_text(f"# campaign trial {w['trial']}: rerun with  fleetctl sim {path} --seed {w['seed']}\n"
                        + yaml.safe_dump(data, sort_keys=False))
        w["mission_file"] = str(path)
        w["rerun"] = f"fleetctl sim {path} --seed {w['seed']}"
        made.append((path, w["seed"]))
    return made


def write_figures(out: Path, table: pa.Table, manifest: dict, report: dict) -> list[Path]:
    """Rates per parameter value and histograms of min separation and convergence time (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fdir = out / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    paths = []
    for v in manifest["varies"]:
        rows = [r for r in report["by_param"] if r["path"] == v["path"]]
        fig, ax = plt.subplots(figsize=(6, 3.5))
        xs = [str(r["value"]) for r in rows]
        for g in report.get("guarantees", GUARANTEES):
            ys = [r[g] if r[g] is not None else np.nan for r in rows]
            ax.plot(xs, ys, marker="o", label=g.replace("_", " "))
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(v["path"])
        ax.set_ylabel("rate over trials")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        p = fdir / f"rates_{v['path'].replace('.', '_')}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    hists = [("min_pair_distance", "minimum pair distance [m]", "min_separation_hist.png"),
             ("convergence_time_s", "velocity-alignment time [s]", "convergence_time_hist.png")]
    if "goal_reached" in report.get("guarantees", ()):
        hists.append(("goal_time_s", "time to the mission's goal [s]", "goal_time_hist.png"))
    for col, label, name in hists:
        vals = [x for x in _col(table, col) if x is not None]
        fig, ax = plt.subplots(figsize=(5, 3.2))
        if vals:
            ax.hist(vals, bins=min(40, max(5, int(math.sqrt(len(vals))))), color="tab:blue", alpha=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("trials")
        ax.set_title(f"{len(vals)} trials")
        fig.tight_layout()
        p = fdir / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(out: Path, table: pa.Table, manifest: dict, plots: bool = True) -> dict:
    report = summarize(table, manifest)
    write_worst_missions(out, manifest, report)
    if plots:
        report["figures"] = [str(p) for p in write_figures(out, table, manifest, report)]
    tmp = out / "report.json.tmp"
    tmp.write_text(json.dumps(report, indent=2))
    os.replace(tmp, out / "report.json")
    return report
