"""fleetctl: distributed consensus and flocking for fleets of PX4 vehicles.

The control laws of the thesis (``../shared/seed/thesis.txt``) as pure, vectorised functions,
their theorem checks, an ideal-model simulator, MAVLink flight against PX4 (or the bundled
``sitl_mock``), log replay and Monte Carlo campaigns. See ``docs/DESIGN.md``.
"""

__version__ = "0.1.0"

from fleetctl import simd as _simd

_simd.configure()  # 512-bit numba vectors on AVX-512 hosts (speed only; see fleetctl/simd.py)
