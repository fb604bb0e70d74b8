"""Proximity graphs, hysteresis, Laplacians, left eigenvectors and connectivity (Sections 2.1,
2.3.1, 3.2). The spectral conditions of Theorems 3.1-3.3 are in :mod:`fleetctl.theory.spectra`."""

from fleetctl.graph.neighbours import (
    Neighbours,
    algebraic_connectivity,
    has_spanning_tree,
    is_connected,
    is_strongly_connected,
    laplacian,
    proximity_neighbours,
)
from fleetctl.graph.hysteresis import Topology, fixed_topology, initial_topology, update_topology

__all__ = [
    "Neighbours",
    "algebraic_connectivity",
    "has_spanning_tree",
    "is_connected",
    "is_strongly_connected",
    "laplacian",
    "proximity_neighbours",
    "Topology",
    "fixed_topology",
    "initial_topology",
    "update_topology",
]
