"""Compiled (numba, ``cache=True``) predict + update of :class:`~fleetctl.runtime.states.KalmanStates`.

One fused loop over vehicles and axes doing, in place, what
:func:`~fleetctl.runtime.states.kf_predict` then :func:`~fleetctl.runtime.states.kf_update` do
with numpy (tests/test_run_states.py asserts they agree to float rounding). The numpy versions
stay the reference; this one is what the outer loop runs: at 250 vehicles the numpy pair
costs ~1 ms of a 50 ms tick in ~60 small array operations, the loop ~0.05 ms.

Shapes: x (N, 3, 4) = (p, v, e_p, e_v) per axis, P (N, 3, 4, 4), a (N, 3) [m/s²], dt (N,) [s],
pred, upd (N,) bool, zp, zv (N, 3) [m, m/s]; the model's τ, σ and the acceleration noise q
(3,) per axis.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_R = 1e-6  # as states._R: the telemetry is the estimate itself (float rounding only)


# eager: compiled (or loaded from numba's cache) when this module is imported, with the one
# signature the filter calls it with (C-contiguous float64 arrays, bool masks), never on a
# flight's first tick (a compile is ~1 s, a cache load ~0.1-0.3 s: a stall the vehicles see)
_F1, _F2, _F3, _F4, _B1 = "float64[::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, :, :, ::1]", "boolean[::1]"
_SIG = (f"void({_F3}, {_F4}, {_F2}, {_F1}, {_B1}, {_B1}, {_F2}, {_F2}, "
        f"{_F1}, {_F1}, {_F1}, {_F1}, {_F1})")


@njit(_SIG, cache=True)
def kf_step(x, P, a, dt, pred, upd, zp, zv, pos_tau, vel_tau, pos_sig, vel_sig, q):  # pragma: no cover - compiled
    N = x.shape[0]
    for i in range(N):
        for k in range(3):
            if pred[i]:
                d = dt[i]
                fp = math.exp(-d / pos_tau[k])
                fv = math.exp(-d / vel_tau[k])
                ak = a[i, k]
                x0 = x[i, k, 0]
                x1 = x[i, k, 1]
                x[i, k, 0] = x0 + d * x1 + 0.5 * d * d * ak
                x[i, k, 1] = x1 + d * ak
                x[i, k, 2] = fp * x[i, k, 2]
                x[i, k, 3] = fv * x[i, k, 3]
                # T = F P (rows), then F P Fᵀ (columns); F = [[1, d, 0, 0], [0, 1, 0, 0], [0, 0, fp, 0], [0, 0, 0, fv]]
                for c in range(4):
                    P[i, k, 0, c] += d * P[i, k, 1, c]
                    P[i, k, 2, c] *= fp
                    P[i, k, 3, c] *= fv
                for r in range(4):
                    P[i, k, r, 0] += d * P[i, k, r, 1]
                    P[i, k, r, 2] *= fp
                    P[i, k, r, 3] *= fv
                qa = q[k]
                P[i, k, 0, 0] += qa * d ** 3 / 3.0
                cc = qa * d ** 2 / 2.0
                P[i, k, 0, 1] += cc
                P[i, k, 1, 0] += cc
                P[i, k, 1, 1] += qa * d
                P[i, k, 2, 2] += pos_sig[k] * pos_sig[k] * (1.0 - fp * fp)
                P[i, k, 3, 3] += vel_sig[k] * vel_sig[k] * (1.0 - fv * fv)
            if upd[i]:
                # P Hᵀ: columns A = P[:, 0] + P[:, 2], B = P[:, 1] + P[:, 3]
                A0 = P[i, k, 0, 0] + P[i, k, 0, 2]
                A1 = P[i, k, 1, 0] + P[i, k, 1, 2]
                A2 = P[i, k, 2, 0] + P[i, k, 2, 2]
                A3 = P[i, k, 3, 0] + P[i, k, 3, 2]
                B0 = P[i, k, 0, 1] + P[i, k, 0, 3]
                B1 = P[i, k, 1, 1] + P[i, k, 1, 3]
                B2 = P[i, k, 2, 1] + P[i, k, 2, 3]
                B3 = P[i, k, 3, 1] + P[i, k, 3, 3]
                s11 = A0 + A2 + _R
                s12 = B0 + B2
                s22 = B1 + B3 + _R
                det = s11 * s22 - s12 * s12
                y1 = zp[i, k] - x[i, k, 0] - x[i, k, 2]
                y2 = zv[i, k] - x[i, k, 1] - x[i, k, 3]
                w1 = (s22 * y1 - s12 * y2) / det
                w2 = (s11 * y2 - s12 * y1) / det
                x[i, k, 0] += A0 * w1 + B0 * w2
                x[i, k, 1] += A1 * w1 + B1 * w2
                x[i, k, 2] += A2 * w1 + B2 * w2
                x[i, k, 3] += A3 * w1 + B3 * w2
                i11 = s22 / det
                i12 = -s12 / det
                i22 = s11 / det
                Av = (A0, A1, A2, A3)
                Bv = (B0, B1, B2, B3)
                KA = np.empty(4)
                KB = np.empty(4)
                for r in range(4):
                    KA[r] = Av[r] * i11 + Bv[r] * i12
                    KB[r] = Av[r] * i12 + Bv[r] * i22
                Q = np.empty((4, 4))
                for r in range(4):
                    for c in range(4):
                        Q[r, c] = P[i, k, r, c] - KA[r] * Av[c] - KB[r] * Bv[c]
                for r in range(4):
                    for c in range(4):
                        P[i, k, r, c] = 0.5 * (Q[r, c] + Q[c, r])
