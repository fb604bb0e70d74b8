"""Frames: the ONLY place in fleetctl where mission ENU meets PX4 NED and geodetic origins.

Conventions
-----------
- **Mission frame**: ENU (x east, y north, z up), metres, with its origin at the fleet
  reference point ``ref`` (latitude [deg], longitude [deg], altitude [m AMSL]).
- **Vehicle local frame**: PX4's LOCAL_POSITION_NED (x north, y east, z down), metres, with its
  origin at the vehicle's own EKF origin (GPS_GLOBAL_ORIGIN), which differs per vehicle.
- ``origin_enu`` of a vehicle is the position of its local-frame origin in the mission frame,
  shape (3,) [m; ENU]. Then for every vehicle::

      p_mission = origin_enu + ned_to_enu(p_local)            (position)
      v_mission = ned_to_enu(v_local)                          (velocity, acceleration)
      p_local   = enu_to_ned(p_mission - origin_enu)           (setpoints go back per vehicle)

- Geodetic <-> local uses PX4's own azimuthal-equidistant map projection
  (``PX4-Autopilot/src/lib/geo/geo.cpp``, ``MapProjection::project``/``reproject``, Earth radius
  6 371 000 m), so offsets agree with what the autopilot computes to the millimetre over a field.
- Origins are applied as translations (what PX4 multi-vehicle setups do); the error against a
  full geodetic round trip is below (1.5 + tan|lat|)·|origin_enu|·|p_local|/R (meridian
  convergence), e.g. about 7 mm at 47° N for a vehicle 130 m from its origin whose origin is
  130 m from the reference (tested over random cases up to 70° latitude).
- 2-D missions (dim = 2) fly at a fixed altitude per vehicle: :func:`lift` appends z,
  :func:`flatten` drops it. 1-D missions use the east axis.

All functions are vectorised: positions may be (3,) or (N, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: PX4 CONSTANTS_RADIUS_OF_EARTH [m]
EARTH_RADIUS = 6371000.0

# ENU <-> NED is the same symmetric permutation with a sign flip on z: (e, n, u) <-> (n, e, -d)


def _swap(x) -> np.ndarray:
    # a permutation and a sign, not a matrix product: a NaN component (an axis left unset, as in
    # a 2-D mission's vertical acceleration feed-forward) must stay on its own axis
    x = np.asarray(x, dtype=float)
    out = x[..., [1, 0, 2]]
    out[..., 2] = -out[..., 2]
    return out


def enu_to_ned(x) -> np.ndarray:
    """ENU vector(s) (..., 3) -> NED (..., 3): (e, n, u) -> (n, e, -u). Works for p, v, a.
    NaN (unset) components stay on their axis."""
    return _swap(x)


def ned_to_enu(x) -> np.ndarray:
    """NED vector(s) (..., 3) -> ENU (..., 3): (n, e, d) -> (e, n, -d). Inverse of enu_to_ned."""
    return _swap(x)


def yaw_ned_to_enu(yaw_ned):
    """Heading [rad] clockwise from north (NED yaw) -> counter-clockwise from east (ENU yaw);
    a float for a scalar, an array for an array (NaN stays NaN)."""
    y = np.arctan2(np.cos(yaw_ned), np.sin(yaw_ned))
    return float(y) if np.ndim(y) == 0 else y


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic point: lat, lon [deg, WGS84], alt [m AMSL]."""

    lat: float
    lon: float
    alt: float

    @classmethod
    def from_e7(cls, lat_e7: int, lon_e7: int, alt_mm: int) -> "GeoPoint":
        """From MAVLink integer fields (degE7, degE7, mm) as in GPS_GLOBAL_ORIGIN / HOME_POSITION."""
        return cls(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3)


def geo_to_ned(ref: GeoPoint, lat, lon, alt) -> np.ndarray:
    """Geodetic point(s) -> NED offset(s) from ``ref`` [m], PX4 MapProjection::project.

    ``lat``, ``lon`` [deg] and ``alt`` [m AMSL] may be scalars or (N,) arrays; returns (3,) or (N, 3).
    """
    lat_r = np.radians(np.asarray(lat, dtype=float))
    lon_r = np.radians(np.asarray(lon, dtype=float))
    rlat, rlon = np.radians(ref.lat), np.radians(ref.lon)
    sin_lat, cos_lat = np.sin(lat_r), np.cos(lat_r)
    cos_dlon = np.cos(lon_r - rlon)
    arg = np.clip(np.sin(rlat) * sin_lat + np.cos(rlat) * cos_lat * cos_dlon, -1.0, 1.0)
    c = np.arccos(arg)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(np.abs(c) < 1e-12, 1.0, c / np.sin(c))
    north = k * (np.cos(rlat) * sin_lat - np.sin(rlat) * cos_lat * cos_dlon) * EARTH_RADIUS
    east = k * cos_lat * np.sin(lon_r - rlon) * EARTH_RADIUS
    down = -(np.asarray(alt, dtype=float) - ref.alt)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)


def ned_to_geo(ref: GeoPoint, ned) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NED offset(s) (..., 3) from ``ref`` -> (lat [deg], lon [deg], alt [m AMSL]); PX4 reproject."""
    ned = np.asarray(ned, dtype=float)
    x = ned[..., 0] / EARTH_RADIUS
    y = ned[..., 1] / EARTH_RADIUS
    rlat, rlon = np.radians(ref.lat), np.radians(ref.lon)
    c = np.sqrt(x * x + y * y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    with np.errstate(invalid="ignore", divide="ignore"):
        lat = np.where(c > 0, np.arcsin(np.clip(cos_c * np.sin(rlat) + x * sin_c * np.cos(rlat) / np.where(c > 0, c, 1.0), -1, 1)), rlat)
        lon = np.where(c > 0, rlon + np.arctan2(y * sin_c, c * np.cos(rlat) * cos_c - x * np.sin(rlat) * sin_c), rlon)
    return np.degrees(lat), np.degrees(lon), ref.alt - ned[..., 2]


def origin_enu_from_geo(ref: GeoPoint, origin: GeoPoint) -> np.ndarray:
    """Mission-frame ENU position (3,) [m] of a vehicle whose local origin is ``origin``."""
    return ned_to_enu(geo_to_ned(ref, origin.lat, origin.lon, origin.alt))


def origin_from_global_and_local(global_lat: float, global_lon: float, global_alt: float,
                                 local_ned) -> GeoPoint:
    """A vehicle's local origin from a simultaneous GLOBAL_POSITION_INT and LOCAL_POSITION_NED.

    The origin is the geodetic point from which the vehicle's position is ``local_ned`` (3,) [m].
    Uses the vehicle's own position as a temporary projection reference, then steps back by
    ``local_ned``; exact to well under a millimetre for offsets of a few kilometres.
    """
    here = GeoPoint(global_lat, global_lon, global_alt)
    lat, lon, alt = ned_to_geo(here, -np.asarray(local_ned, dtype=float))
    # fixed-point refinement: project from the candidate origin and move it by the residual
    # (moving the origin by δ shifts the projected position by about -δ)
    cand = GeoPoint(float(lat), float(lon), float(alt))
    for _ in range(3):
        resid = geo_to_ned(cand, global_lat, global_lon, global_alt) - np.asarray(local_ned, dtype=float)
        lat, lon, alt = ned_to_geo(cand, resid)
        cand = GeoPoint(float(lat), float(lon), float(alt))
    return cand


def reference_from_origin(origin: GeoPoint, origin_enu) -> GeoPoint:
    """The mission frame's geodetic origin that places a vehicle whose local origin is
    ``origin`` (geodetic) at ``origin_enu`` (3,) [m; ENU] (inverse of :func:`origin_enu_from_geo`)."""
    return origin_from_global_and_local(origin.lat, origin.lon, origin.alt, enu_to_ned(origin_enu))


def origin_from_home(home: GeoPoint, home_local_ned) -> GeoPoint:
    """A vehicle's local origin from HOME_POSITION (home geodetic + home's local x, y, z NED)."""
    return origin_from_global_and_local(home.lat, home.lon, home.alt, home_local_ned)


def local_to_mission(p_local_ned, origin_enu) -> np.ndarray:
    """Local NED position(s) (..., 3) of vehicle(s) with ``origin_enu`` (..., 3) -> mission ENU."""
    return np.asarray(origin_enu, dtype=float) + ned_to_enu(p_local_ned)


def mission_to_local(p_enu, origin_enu) -> np.ndarray:
    """Mission ENU position(s) (..., 3) -> each vehicle's local NED (..., 3) (setpoints)."""
    return enu_to_ned(np.asarray(p_enu, dtype=float) - np.asarray(origin_enu, dtype=float))


def lift(x, dim: int, z=0.0) -> np.ndarray:
    """Mission vectors (N, dim) -> (N, 3) ENU. dim 1 uses east; dim 2 (east, north) gets ``z``
    (scalar or (N,)) as the third component; dim 3 is returned as is. ``z`` is an altitude [m]
    for positions and 0 for velocities/accelerations."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        return lift(x[None, :], dim, z)[0]
    n = x.shape[0]
    out = np.zeros((n, 3))
    out[:, :dim] = x[:, :dim]
    if dim < 3:
        out[:, 2] = np.broadcast_to(np.asarray(z, dtype=float), (n,))
    return out


def flatten(x3, dim: int) -> np.ndarray:
    """(N, 3) ENU -> mission (N, dim): the first ``dim`` components (east[, north[, up]])."""
    x3 = np.asarray(x3, dtype=float)
    return x3[..., :dim].copy()


def layer_altitudes(n: int, altitude: float, stagger: float) -> np.ndarray:
    """Per-vehicle altitudes (n,) [m above the reference]: ``altitude + k·stagger`` for k = 0..n-1."""
    return altitude + stagger * np.arange(n, dtype=float)


def mission_to_geo(ref: GeoPoint, p_enu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mission ENU position(s) (..., 3) [m] -> (lat [deg], lon [deg], alt [m AMSL]) with the
    mission frame's geodetic origin ``ref`` (PX4 reproject; inverse of the projection that
    places the vehicles' origins)."""
    return ned_to_geo(ref, enu_to_ned(p_enu))


def quaternion_yaw_enu(yaw_enu) -> np.ndarray:
    """Rotation(s) about +z (up) by ``yaw_enu`` [rad, counter-clockwise from east] as
    quaternions (..., 4) ordered (x, y, z, w): the orientation of a body whose forward axis
    points along ``yaw_enu`` in the ENU mission frame."""
    y = np.asarray(yaw_enu, dtype=float)
    out = np.zeros(y.shape + (4,))
    out[..., 2] = np.sin(y / 2)
    out[..., 3] = np.cos(y / 2)
    return out


def quaternion_frd_ned_to_flu_enu(roll, pitch, yaw) -> np.ndarray:
    """PX4 attitude (roll, pitch, yaw [rad]: the FRD body in NED, ZYX Euler angles as in
    ATTITUDE) -> orientation of the FLU body (x forward, y left, z up) in the ENU mission
    frame as quaternions (..., 4) ordered (x, y, z, w). R_enu_flu = T · R_ned_frd · F with
    T = the ENU<->NED swap and F = diag(1, -1, -1)."""
    r, p, y = (np.asarray(a, dtype=float) for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    # R_ned_frd (ZYX): rows n, e, d
    R = np.empty(np.broadcast(r, p, y).shape + (3, 3))
    R[..., 0, 0] = cp * cy
    R[..., 0, 1] = sr * sp * cy - cr * sy
    R[..., 0, 2] = cr * sp * cy + sr * sy
    R[..., 1, 0] = cp * sy
    R[..., 1, 1] = sr * sp * sy + cr * cy
    R[..., 1, 2] = cr * sp * sy - sr * cy
    R[..., 2, 0] = -sp
    R[..., 2, 1] = sr * cp
    R[..., 2, 2] = cr * cp
    M = R[..., [1, 0, 2], :]          # T · R: rows (e, n, u) = (n-row -> e ...), u = -d
    M[..., 2, :] *= -1.0
    M[..., :, 1] *= -1.0              # · F: body y, z flip (FRD -> FLU)
    M[..., :, 2] *= -1.0
    return _quat_from_matrix(M)


def _quat_from_matrix(M) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) (x, y, z, w), w >= 0."""
    m00, m11, m22 = M[..., 0, 0], M[..., 1, 1], M[..., 2, 2]
    w = np.sqrt(np.maximum(0.0, 1 + m00 + m11 + m22)) / 2
    x = np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22)) / 2
    y = np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22)) / 2
    z = np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22)) / 2
    x = np.copysign(x, M[..., 2, 1] - M[..., 1, 2])
    y = np.copysign(y, M[..., 0, 2] - M[..., 2, 0])
    z = np.copysign(z, M[..., 1, 0] - M[..., 0, 1])
    q = np.stack([x, y, z, w], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
