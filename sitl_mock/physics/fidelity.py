"""Fly the PX4 SIH reference manoeuvres on the mock, K seeds at a time, truth beside estimate.

The reference (``tests/data/px4_sih``, recorded by ``benchmarks/px4/record.py`` on real PX4 SIH,
figures in ``docs/px4_reference.md``) is a set of flights per tuning and manoeuvre, each with
the true and the estimated state. :func:`fly_segments` flies the recorder's procedure directly
through :class:`~sitl_mock.physics.quad.QuadBank` (no MAVLink, no clock) on K vehicles with
independent estimator seeds: arm, take off 2 s later to 5 m (a position setpoint climbing at
MPC_TKO_SPEED 1.5 m/s about the estimated position at arming), hold, 16 s after arming zero
velocity for 4 s (the offboard lead-in), then at t = 0 (20 s after arming) the segments, each
setpoint re-sent at 20 Hz, all of it acting on the estimate as PX4 does. It returns the flights
in the reference's own layout (:class:`MockFlight`: ``t``, ``truth_pos``, ``truth_vel``,
``est_pos`` about the EKF origin, ``est_vel``, ``origin_ned``), so one analysis
(``benchmarks/px4/analyse.py``) measures PX4 and the mock alike; ``benchmarks/mock_fidelity.py``
compares them as distributions (``docs/mock_fidelity.md``).

There is no wind: SIH has none. The "common wind" once fitted here reproduced the single noise
realisation that the earlier recordings (PX4's default EKF2, SIH's constant noise seed) shared;
the estimator model (:mod:`.estimator`) now produces such drifts as PX4 does, from the estimate
error the controllers act on.

Segment rows (as in the reference files): start, end (s), kind (0 velocity, 1 position hold at
the estimate at the segment's start, 2 velocity + acceleration feed-forward, 3 acceleration
only), p (3), v (3), a (3), NED.
"""

from __future__ import annotations

import glob
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .params import QuadParams
from .quad import QuadBank
from .setpoints import Setpoints

__all__ = ["MockFlight", "fly_segments", "reference_dir", "load_reference", "segments_of",
           "TAKEOFF_ALT_M", "TAKEOFF_SPEED_M_S"]

TAKEOFF_ALT_M = 5.0      # MIS_TAKEOFF_ALT of the reference flights
TAKEOFF_SPEED_M_S = 1.5  # MPC_TKO_SPEED
ARM_TO_TAKEOFF_S = 2.0
ARM_TO_LEADIN_S = 16.0
LEADIN_S = 4.0


@dataclass
class MockFlight:
    """One flight in the reference layout (NED m, m/s; ``t`` s from the first segment's start).

    ``est_pos`` is about the vehicle's EKF origin, ``origin_ned`` that origin in the truth frame,
    so ``est_pos + origin_ned - truth_pos`` is the estimate error, as for the PX4 files.
    """

    t: np.ndarray
    truth_pos: np.ndarray
    truth_vel: np.ndarray
    est_pos: np.ndarray
    est_vel: np.ndarray
    origin_ned: np.ndarray
    segments: np.ndarray
    meta: dict = field(default_factory=dict)

    def arrays(self) -> dict:
        return {"t": self.t, "truth_pos": self.truth_pos, "truth_vel": self.truth_vel,
                "est_pos": self.est_pos, "est_vel": self.est_vel, "origin_ned": self.origin_ned,
                "segments": self.segments}


def reference_dir() -> Path:
    """``tests/data/px4_sih`` of this repository."""
    return Path(__file__).resolve().parents[2] / "tests" / "data" / "px4_sih"


def load_reference(tuning: str, manoeuvre: str, data_dir=None) -> list[dict]:
    """The reference flights of one tuning and manoeuvre: dicts of arrays plus ``meta``."""
    d = Path(data_dir) if data_dir is not None else reference_dir()
    files = sorted(glob.glob(os.path.join(d, tuning, manoeuvre, "*.npz")))
    if not files:
        raise ValueError(f"{d}/{tuning}/{manoeuvre}: no reference flights (*.npz)")
    out = []
    for f in files:
        with np.load(f) as z:
            a = {k: z[k] for k in z.files if k != "meta"}
            a["meta"] = json.loads(str(z["meta"]))
        out.append(a)
    return out


def segments_of(flights: list[dict]) -> np.ndarray:
    """A manoeuvre's segment table (k, 12): the per-flight tables' median (they differ by the
    few ms of setpoint timing)."""
    segs = [np.asarray(f["segments"], float) for f in flights if "segments" in f]
    k = min(len(s) for s in segs)
    return np.median(np.stack([s[:k] for s in segs]), axis=0)


def fly_segments(segments, k: int, estimator="tuned", seed: int = 0,
                 params: QuadParams | None = None, physics_hz: float = 250.0,
                 grid_hz: float = 10.0, setpoint_hz: float = 20.0) -> list[MockFlight]:
    """Fly the reference procedure with ``segments`` (m, 12) on ``k`` vehicles at once.

    Vehicle j's estimator draws from ``default_rng([seed, j])``, so flights differ across j
    and repeat for a given seed. Returns k :class:`MockFlight` sampled at ``grid_hz`` from
    t = -4 s (the lead-in) to the last segment's end.
    """
    segs = np.asarray(segments, float).reshape(-1, 12)
    if k < 1:
        raise ValueError(f"fly_segments.k: expected >= 1, got {k!r}")
    dt = 1.0 / physics_hz
    per_sp = max(1, int(round(physics_hz / setpoint_hz)))
    per_grid = max(1, int(round(physics_hz / grid_hz)))
    bank = QuadBank(k, params if params is not None else QuadParams(), np.zeros((k, 3)),
                    seed=seed, estimator=estimator)
    sp = Setpoints.empty(k)
    bank.armed[:] = True
    t_end = float(segs[-1, 1])
    n_before = int(round((ARM_TO_LEADIN_S + LEADIN_S) * physics_hz))
    n_total = n_before + int(round(t_end * physics_hz))
    i_takeoff = int(round(ARM_TO_TAKEOFF_S * physics_hz))
    i_leadin = int(round(ARM_TO_LEADIN_S * physics_hz))
    i_rec = i_leadin
    start_est = bank.est_pos_ned.copy()
    hold_xy = start_est[:, :2].copy()
    z_target = start_est[:, 2] - TAKEOFF_ALT_M
    z_sp = start_est[:, 2].copy()
    rows = []
    seg_j = -1
    for i in range(n_total):
        t = (i - n_before) * dt  # manoeuvre time
        if i < i_leadin:
            if i >= i_takeoff:
                z_sp = np.maximum(z_target, z_sp - TAKEOFF_SPEED_M_S * dt)
                climbing = z_sp > z_target
                sp.pos[:, 0:2] = hold_xy
                sp.pos[:, 2] = z_sp
                sp.vel[:] = np.nan
                sp.vel[:, 2] = np.where(climbing, -TAKEOFF_SPEED_M_S, np.nan)
            else:  # armed on the ground, idle: hold the start point
                sp.pos[:] = start_est
                sp.pos[:, 2] = start_est[:, 2] + 1.0  # below ground: stays down
            sp.acc[:] = np.nan
        elif i % per_sp == 0 or i == i_leadin:
            sp.pos[:] = np.nan
            sp.acc[:] = np.nan
            if t < 0:
                sp.vel[:] = 0.0
            else:
                j = int(np.searchsorted(segs[:, 0], t + 1e-9, side="right")) - 1
                j = min(max(j, 0), len(segs) - 1)
                kind, p, v, a = int(segs[j, 2]), segs[j, 3:6], segs[j, 6:9], segs[j, 9:12]
                if j != seg_j and kind == 1:
                    hold = bank.est_pos_ned.copy()
                seg_j = j
                if kind == 0:
                    sp.vel[:] = v
                elif kind == 1:
                    sp.pos[:] = hold
                    sp.vel[:] = np.nan
                elif kind == 2:
                    sp.vel[:] = v
                    sp.acc[:] = a
                else:
                    sp.vel[:] = np.nan
                    sp.acc[:] = a
        if i >= i_rec and (i - i_rec) % per_grid == 0:
            rows.append((t, bank.pos_ned.copy(), bank.vel_ned.copy(), bank.est_pos_ned.copy(),
                         bank.est_vel_ned.copy()))
        bank.step(dt, sp)
    t_grid = np.array([r[0] for r in rows])
    tp, tv, ep, ev = (np.stack([r[q] for r in rows], axis=1) for q in range(1, 5))  # (k, T, 3)
    origin = bank.estimator.origin_offset
    prof = bank.estimator.profile.name
    return [MockFlight(t_grid, tp[j], tv[j], ep[j] - origin[j], ev[j], origin[j].copy(), segs,
                       {"tuning": prof, "seed": int(seed), "vehicle": j, "source": "sitl_mock"})
            for j in range(k)]
