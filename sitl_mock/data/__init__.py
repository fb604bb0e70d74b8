"""Data shipped with the mock: PX4's parameter sets (see ``README.md`` beside this file).

``px4_params_quad.json.xz`` (airframe 10040 sihsim_quadx) and ``px4_params_rover.json.xz``
(10045 sihsim_rover_ackermann) were downloaded over MAVLink from real PX4 SITL at boot and
merged with PX4's parameter metadata; PX4 is BSD-3-Clause (``LICENSE.PX4``).
"""

from __future__ import annotations

import json
import lzma
from importlib import resources

__all__ = ["px4_params", "AIRFRAMES"]

#: vehicle kind -> data file
AIRFRAMES = {"quad": "px4_params_quad.json.xz", "rover": "px4_params_rover.json.xz"}


def px4_params(kind: str) -> dict:
    """The parsed parameter file of ``kind`` ("quad" or "rover"). Not cached: the mock builds
    its shared table from it once (``sitl_mock.autopilot.params.load_table``)."""
    if kind not in AIRFRAMES:
        raise KeyError(f"no PX4 parameter set for vehicle kind {kind!r} (known: {', '.join(AIRFRAMES)})")
    raw = resources.files(__name__).joinpath(AIRFRAMES[kind]).read_bytes()
    return json.loads(lzma.decompress(raw))
