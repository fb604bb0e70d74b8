"""Parameters of consensus on a fixed digraph (Theorems 3.1-3.3): the gains κ1, κ2 against the
threshold (3.14)/(3.23) on κ2²/κ1."""

from __future__ import annotations

from fleetctl.certify.params.base import gain_param

_LAW = ("consensus-digraph",)

PARAMS = [
    gain_param("kappa1", _LAW, "κ2²/κ1 against the threshold (3.14)/(3.23): smaller κ1"),
    gain_param("kappa2", _LAW, "κ2²/κ1 against the threshold (3.14)/(3.23): larger κ2"),
]
