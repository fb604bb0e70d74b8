"""How the compiled simulator is compiled: the numba options of its kernels, and one cache
stamp for the whole package.

Options. :data:`FM` for the kernels, :data:`INL` for the small functions inlined into them
(numba-IR inlining, so an inlined function costs no call and vectorises with its caller):

- ``error_model="numpy"`` drops the ZeroDivisionError branch numba puts behind every division
  (it blocks vectorisation);
- ``fastmath={"contract"}`` lets LLVM fuse a*b + c into FMA and allows nothing else: no
  reassociation, every sum is taken in a fixed order, so a trial gives the same bits on every
  worker and at every vector width (:mod:`fleetctl.simd`);
- ``cache=True``: compiled code is kept in numba's on-disk cache, so campaign workers load it
  instead of compiling.

Cache freshness. numba keys a function's cache entry on the source of its own file only. A kernel
that inlines or calls a function of a sibling module would keep running the sibling's old code
after the sibling is edited (or after an upgrade that changes only the sibling). Every function of
this package is therefore cached through :class:`_PackageLocator`: numba's own locator (same cache
directory and file names) with a source stamp that also holds :data:`SOURCE_DIGEST`, a digest of
all the package's modules, so that editing any of them recompiles all of them. The kernels call
no compiled code outside this package (keep it so, or add that code to the digest).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from numba.core import caching

FM = dict(cache=True, error_model="numpy", fastmath={"contract"})
INL = dict(inline="always", **FM)

_HERE = os.path.dirname(os.path.realpath(__file__))


def source_digest(folder: str | os.PathLike = _HERE) -> str:
    """sha256 over the names and contents of the ``*.py`` files in ``folder``, in name order."""
    h = hashlib.sha256()
    for f in sorted(Path(folder).glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


SOURCE_DIGEST = source_digest()


# numba's locator classes (CacheImpl was _CacheImpl before numba 0.61)
_IMPL = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
_LOCATOR = getattr(caching, "_CacheLocator", None)


class _PackageLocator(_LOCATOR or object):
    """numba's cache locator for a function defined in this package (the first of numba's own
    locators that accepts it), its source stamp extended by :data:`SOURCE_DIGEST`."""

    def __init__(self, inner):
        self._inner = inner
        self._py_file = getattr(inner, "_py_file", None)  # numba names it in a can't-cache warning

    def ensure_cache_path(self):
        self._inner.ensure_cache_path()

    def get_cache_path(self):
        return self._inner.get_cache_path()

    def get_source_stamp(self):
        return (self._inner.get_source_stamp(), SOURCE_DIGEST)

    def get_disambiguator(self):
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func, py_file):
        if os.path.dirname(os.path.realpath(py_file)) != _HERE:
            return None
        for other in _IMPL._locator_classes:
            if other is not cls:
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
        return None


def _register() -> bool:
    """Put :class:`_PackageLocator` first in numba's locator list; False (numba's per-file stamps
    then apply) if this numba has no such list. tests/test_sweep_compiled.py asserts it is in
    effect. NUMBA_CACHE_LOCATOR_CLASSES, when set, replaces numba's list and this locator with it."""
    if _IMPL is None or _LOCATOR is None or not isinstance(getattr(_IMPL, "_locator_classes", None), list):
        return False
    if _PackageLocator not in _IMPL._locator_classes:
        _IMPL._locator_classes.insert(0, _PackageLocator)
    return True


# before any kernel of the package is decorated: every module imports this one first
REGISTERED = _register()
