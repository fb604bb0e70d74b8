"""Vector width of fleetctl's numba kernels.

LLVM vectorises numba loops for at most 256-bit registers on every Intel AVX-512 CPU (its
"prefer-256-bit" tuning, a guard against the frequency drop of early AVX-512 parts); on AMD's
AVX-512 CPUs (Zen 4, Zen 5) it uses 512-bit registers by default. The campaign's compiled loop
(:mod:`fleetctl.sim.compiled`) is bound by the per-pair arithmetic, which runs about 10-15 %
faster with 512-bit registers on the machine in the README. :func:`configure` sets the width
explicitly, so it is the same on either vendor, when

- the host has AVX-512F,
- numba has not been imported yet in this process (its settings are read once, at import), and
- the user has not set ``NUMBA_CPU_FEATURES`` themselves:

``NUMBA_CPU_FEATURES`` = the host's features + ``-prefer-256-bit`` (512-bit vectors), or
+ ``+prefer-256-bit`` when ``FLEETCTL_VECTOR_WIDTH=256`` (the opt-out: 256-bit vectors, also on
AMD hosts, where leaving numba's default would keep 512).

It changes speed only: the kernels never reassociate floating-point sums, so every lane computes
exactly what the scalar code would and results are bit-identical at either width (asserted by
tests/test_sweep_compiled.py). The setting is an environment variable, so worker processes a
campaign starts inherit it and load the same numba cache entries as the parent.
"""

from __future__ import annotations

import os
import sys

_ENV = "NUMBA_CPU_FEATURES"


def _host_has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return " avx512f" in line
    except OSError:
        pass
    return False


def configure() -> bool:
    """Set numba's vector width on AVX-512 hosts: 512 bit, or 256 with ``FLEETCTL_VECTOR_WIDTH=256``
    (see the module docstring); returns whether a setting was made."""
    narrow = os.environ.get("FLEETCTL_VECTOR_WIDTH", "").strip() == "256"
    if _ENV in os.environ or "numba" in sys.modules or not _host_has_avx512():
        return False
    try:
        import llvmlite.binding as llb

        features = llb.get_host_cpu_features().flatten()
    except Exception:  # no llvmlite, or it cannot read the host: leave numba's default
        return False
    if "+avx512f" not in features.split(","):
        return False
    os.environ[_ENV] = features + (",+prefer-256-bit" if narrow else ",-prefer-256-bit")
    return True
