"""PX4's map projection (azimuthal equidistant, lib/geo) between NED metres and WGS-84 degrees.

``reproject(ned (n, 3), home (lat_deg, lon_deg, alt_m)) -> lat (n,), lon (n,), alt_amsl (n,)``
and ``project(lat, lon, home) -> north (n,), east (n,)``; radius 6 371 000 m as in PX4.
"""

from __future__ import annotations

import numpy as np

R_EARTH = 6371000.0

__all__ = ["reproject", "project", "R_EARTH"]


def reproject(ned: np.ndarray, home) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World NED (n, 3) m relative to ``home`` -> latitude, longitude (deg), altitude AMSL (m)."""
    lat0, lon0, alt0 = np.radians(home[0]), np.radians(home[1]), float(home[2])
    x = ned[:, 0] / R_EARTH
    y = ned[:, 1] / R_EARTH
    c = np.hypot(x, y)
    safe = np.where(c > 0, c, 1.0)
    sin_c, cos_c = np.sin(c), np.cos(c)
    sl, cl = np.sin(lat0), np.cos(lat0)
    lat = np.where(c > 0, np.arcsin(np.clip(cos_c * sl + x * sin_c * cl / safe, -1, 1)), lat0)
    lon = np.where(c > 0, lon0 + np.arctan2(y * sin_c, safe * cl * cos_c - x * sl * sin_c), lon0)
    return np.degrees(lat), np.degrees(lon), alt0 - ned[:, 2]


def project(lat_deg, lon_deg, home) -> tuple[np.ndarray, np.ndarray]:
    """Latitude, longitude (deg) -> north, east (m) from ``home`` (inverse of :func:`reproject`)."""
    lat0, lon0 = np.radians(home[0]), np.radians(home[1])
    lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lon = np.radians(np.asarray(lon_deg, dtype=np.float64))
    sl0, cl0 = np.sin(lat0), np.cos(lat0)
    sl, cl = np.sin(lat), np.cos(lat)
    cdl = np.cos(lon - lon0)
    arg = np.clip(sl0 * sl + cl0 * cl * cdl, -1.0, 1.0)
    c = np.arccos(arg)
    k = np.where(np.abs(c) > 0, c / np.where(np.abs(c) > 0, np.sin(c), 1.0), 1.0)
    north = k * (cl0 * sl - sl0 * cl * cdl) * R_EARTH
    east = k * cl * np.sin(lon - lon0) * R_EARTH
    return north, east
