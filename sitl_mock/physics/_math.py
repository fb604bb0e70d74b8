"""Small scalar helpers (numba-compiled) shared by the vehicle kernels.

Quaternions are (w, x, y, z), Hamilton convention, rotating body FRD vectors into NED.
"""

from __future__ import annotations

import math

from numba import njit

_JIT = dict(cache=True, nogil=True, fastmath=False)
G = 9.80665  # m/s^2, PX4's CONSTANTS_ONE_G


@njit(**_JIT)
def quat_to_rot(w, x, y, z, R):
    """Fill the 3x3 array R with the rotation body->NED of the unit quaternion (w, x, y, z)."""
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(**_JIT)
def rot_to_quat(R):
    """Unit quaternion (w, x, y, z) of the rotation matrix R (Shepperd's method), w >= 0."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        w = 0.25 * s
        x = (R[2, 1] - R[1, 2]) / s
        y = (R[0, 2] - R[2, 0]) / s
        z = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        w = (R[2, 1] - R[1, 2]) / s
        x = 0.25 * s
        y = (R[0, 1] + R[1, 0]) / s
        z = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        w = (R[0, 2] - R[2, 0]) / s
        x = (R[0, 1] + R[1, 0]) / s
        y = 0.25 * s
        z = (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        w = (R[1, 0] - R[0, 1]) / s
        x = (R[0, 2] + R[2, 0]) / s
        y = (R[1, 2] + R[2, 1]) / s
        z = 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    nrm = math.sqrt(w * w + x * x + y * y + z * z)
    return w / nrm, x / nrm, y / nrm, z / nrm


@njit(**_JIT)
def quat_yaw(w, x, y, z):
    """Yaw (rad) of the ZYX Euler angles of the quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(**_JIT)
def wrap_pi(a):
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(**_JIT)
def clamp(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


@njit(**_JIT)
def qmul(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product a (x) b."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit(**_JIT)
def quat_between(sx, sy, sz, tx, ty, tz):
    """Shortest rotation (w, x, y, z) taking unit vector s onto unit vector t."""
    cx = sy * tz - sz * ty
    cy = sz * tx - sx * tz
    cz = sx * ty - sy * tx
    d = sx * tx + sy * ty + sz * tz
    if d < -1.0 + 1e-9:
        # opposite vectors: 180 deg about any axis orthogonal to s
        ax_, ay_, az_ = abs(sx), abs(sy), abs(sz)
        if ax_ <= ay_ and ax_ <= az_:
            ox, oy, oz = 1.0, 0.0, 0.0
        elif ay_ <= az_:
            ox, oy, oz = 0.0, 1.0, 0.0
        else:
            ox, oy, oz = 0.0, 0.0, 1.0
        cx = sy * oz - sz * oy
        cy = sz * ox - sx * oz
        cz = sx * oy - sy * ox
        n = math.sqrt(cx * cx + cy * cy + cz * cz)
        return 0.0, cx / n, cy / n, cz / n
    w = 1.0 + d
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return w / n, cx / n, cy / n, cz / n
