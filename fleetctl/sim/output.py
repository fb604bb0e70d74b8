"""Writing a simulation's outputs atomically.

``write_outputs(result, out_dir)`` builds everything in a temporary sibling directory
``.<name>.tmp-XXXX`` and renames it onto ``out_dir`` only when all files are complete, so an
error (or Ctrl-C) never leaves a half-written ``out_dir``. An existing ``out_dir`` is replaced
only if it is empty or an earlier fleetctl output (it holds a ``summary.json``); anything else
is refused.

Files:
    summary.json    the summary dict of :func:`fleetctl.sim.simulate` (+ ``outputs``)
    trajectory.npz  t (T,) [s]; p, v, u (T, N, n) [m, m/s, N; ENU, agent axis 0-based];
                    energy (T,); n_edges (T,); mass (N,); input_bound (N,) if bounded;
                    sigma (T, N) if the law has σ_i (4.19); leader_p, leader_v (T, n) if a
                    leader; edges_initial, edges_final (2, E) [src; dst] 0-based;
                    switch_times (S,) [s]; doc (str) repeating this list.
    *.png           figures of :mod:`fleetctl.plots` (unless ``plots=False``)
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from fleetctl.errors import UsageError
from fleetctl.jsonutil import json_safe

__all__ = ["write_outputs", "TRAJECTORY_DOC"]

TRAJECTORY_DOC = (
    "t (T,) s; p,v,u (T,N,n) m, m/s, N in mission frame ENU, agent axis 0-based (agent k = row k-1); "
    "u = law input before the last-guard clamp; energy (T,) collective energy of the law; "
    "n_edges (T,) directed edges in force; mass (N,) kg; input_bound (N,) (if bounded); "
    "sigma (T,N) collision indicators (4.19) (flocking laws); leader_p, leader_v (T,n) (if leader); "
    "edges_initial, edges_final (2,E) rows src,dst 0-based (dst receives from src); switch_times (S,) s"
)


def summary_json(summary: dict) -> str:
    return json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"


def _check_target(out: Path) -> None:
    if out.exists():
        if not out.is_dir():
            raise UsageError(f"{out}: --out exists and is not a directory")
        entries = list(out.iterdir())
        if entries and not (out / "summary.json").exists():
            raise UsageError(f"{out}: --out exists and is not an earlier fleetctl output (no summary.json); choose another directory")


def write_outputs(result, out_dir, *, plots: bool = True) -> Path:
    """Write summary.json, trajectory.npz and (optionally) the figures into ``out_dir``.

    Returns the output directory. Raises UsageError (exit 2) when ``out_dir`` cannot be used.
    """
    out = Path(out_dir)
    _check_target(out)
    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{out}: cannot create the output directory: {e.strerror}") from None
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    try:
        arrays = dict(t=result.t, p=result.p, v=result.v, u=result.u, energy=result.energy,
                      n_edges=result.n_edges, mass=np.asarray(result.mission.mass),
                      edges_initial=result.edges_initial, edges_final=result.edges_final,
                      switch_times=result.switch_times, doc=np.array(TRAJECTORY_DOC))
        if result.mission.input_bound is not None:
            arrays["input_bound"] = np.asarray(result.mission.input_bound)
        if result.sigma is not None:
            arrays["sigma"] = result.sigma
        if result.leader_p is not None:
            arrays["leader_p"] = result.leader_p
            arrays["leader_v"] = result.leader_v
        np.savez_compressed(tmp / "trajectory.npz", **arrays)
        figures: list[str] = []
        if plots:
            from fleetctl.plots import write_figures

            figures = [str(p.name) for p in write_figures(result, tmp)]
        summary = dict(result.summary)
        summary["outputs"] = {"trajectory": "trajectory.npz", "figures": figures}
        (tmp / "summary.json").write_text(summary_json(summary), encoding="utf-8")
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.rename(out, old / "prev")
        os.rename(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
