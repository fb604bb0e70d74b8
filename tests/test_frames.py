"""fleetctl.link.frames: ENU <-> NED, PX4 map projection, per-vehicle origins, 2-D lifting."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fleetctl.link import frames
from fleetctl.link.frames import GeoPoint

finite = st.floats(-1e4, 1e4, allow_nan=False)
vecs = arrays(np.float64, st.tuples(st.integers(1, 20), st.just(3)), elements=finite)
ref_pts = st.builds(GeoPoint, st.floats(-70, 70), st.floats(-179, 179), st.floats(-100, 3000))


def test_axes():
    # east 1, north 2, up 3  ->  north 2, east 1, down -3
    assert np.allclose(frames.enu_to_ned([1, 2, 3]), [2, 1, -3])
    assert np.allclose(frames.ned_to_enu([2, 1, -3]), [1, 2, 3])
    assert np.isclose(frames.yaw_ned_to_enu(0.0), np.pi / 2)       # facing north
    assert np.isclose(frames.yaw_ned_to_enu(np.pi / 2), 0.0)       # facing east


@given(vecs)
def test_enu_ned_roundtrip_and_norm(x):
    y = frames.enu_to_ned(x)
    assert np.allclose(frames.ned_to_enu(y), x)
    assert np.allclose(np.linalg.norm(y, axis=1), np.linalg.norm(x, axis=1))
    assert np.allclose(y[:, 2], -x[:, 2])


@settings(max_examples=200)
@given(ref_pts, arrays(np.float64, (8, 3), elements=st.floats(-3000, 3000)))
def test_projection_roundtrip(ref, ned):
    lat, lon, alt = frames.ned_to_geo(ref, ned)
    back = frames.geo_to_ned(ref, lat, lon, alt)
    assert np.allclose(back, ned, atol=1e-4)


def test_projection_scale_matches_px4_constants():
    ref = GeoPoint(47.397742, 8.545594, 488.0)
    # one arc-second of latitude north ~ R·π/180/3600
    n = frames.geo_to_ned(ref, ref.lat + 1 / 3600, ref.lon, ref.alt)
    assert np.isclose(n[0], frames.EARTH_RADIUS * np.pi / 180 / 3600, rtol=1e-6)
    assert abs(n[1]) < 1e-6 and n[2] == 0
    e = frames.geo_to_ned(ref, ref.lat, ref.lon + 1e-4, ref.alt + 2.0)
    assert np.isclose(e[1], frames.EARTH_RADIUS * np.radians(1e-4) * np.cos(np.radians(ref.lat)), rtol=1e-5)
    assert e[2] == -2.0


@settings(max_examples=100)
@given(ref_pts, arrays(np.float64, (3,), elements=st.floats(-500, 500)),
       arrays(np.float64, (3,), elements=st.floats(-200, 200)))
def test_origin_recovery_from_global_and_local(ref, origin_ned, local):
    """A vehicle whose origin is at ``origin_ned`` from ref, at ``local`` in its own frame:
    the origin recovered from (global, local) and its mission position agree with the truth."""
    olat, olon, oalt = frames.ned_to_geo(ref, origin_ned)
    origin = GeoPoint(float(olat), float(olon), float(oalt))
    glat, glon, galt = frames.ned_to_geo(origin, local)
    rec = frames.origin_from_global_and_local(float(glat), float(glon), float(galt), local)
    oenu = frames.origin_enu_from_geo(ref, rec)
    assert np.allclose(oenu, frames.ned_to_enu(origin_ned), atol=2e-3)
    p_mission = frames.local_to_mission(local, oenu)
    p_true = frames.ned_to_enu(frames.geo_to_ned(ref, glat, glon, galt))
    # origins are applied as translations: exact up to the projection's curvature term
    # (1.5 + tan|lat|)·|origin|·|local|/R, documented in frames.py
    curv = 1.5 + abs(np.tan(np.radians(ref.lat)))  # meridian convergence grows with latitude
    tol = 1e-3 + curv * np.linalg.norm(origin_ned[:2]) * np.linalg.norm(local[:2]) / frames.EARTH_RADIUS
    assert np.linalg.norm(p_mission - p_true) <= tol


@given(vecs, vecs)
def test_mission_local_roundtrip(p, o):
    m = min(len(p), len(o))
    p, o = p[:m], o[:m]
    loc = frames.mission_to_local(p, o)
    assert np.allclose(frames.local_to_mission(loc, o), p)
    # translation of the origin shifts the local frame, not the mission position
    assert np.allclose(frames.mission_to_local(p + 1.0, o + 1.0), loc)


def test_lift_flatten():
    p2 = np.array([[1.0, 2.0], [3.0, 4.0]])
    p3 = frames.lift(p2, 2, z=[5.0, 6.0])
    assert np.allclose(p3, [[1, 2, 5], [3, 4, 6]])
    assert np.allclose(frames.flatten(p3, 2), p2)
    assert np.allclose(frames.lift(np.array([[7.0]]), 1, z=2.0), [[7, 0, 2]])
    assert np.allclose(frames.lift(np.ones((2, 3)), 3), np.ones((2, 3)))
    assert np.allclose(frames.layer_altitudes(3, 5.0, 1.5), [5, 6.5, 8])


def test_unset_axes_stay_unset_through_the_frame_swap():
    """A 2-D mission leaves the vertical acceleration feed-forward unset (NaN); the conversion
    must keep the horizontal components (a matrix product would spread the NaN to every axis)."""
    from fleetctl.link import frames

    a = np.array([[0.1, 0.2, np.nan], [np.nan, -1.0, 2.0]])
    ned = frames.enu_to_ned(a)
    assert ned[0, 0] == 0.2 and ned[0, 1] == 0.1 and np.isnan(ned[0, 2])
    assert ned[1, 0] == -1.0 and np.isnan(ned[1, 1]) and ned[1, 2] == -2.0
    back = frames.ned_to_enu(ned)
    assert np.array_equal(np.isnan(back), np.isnan(a)) and np.allclose(back[~np.isnan(a)], a[~np.isnan(a)])
