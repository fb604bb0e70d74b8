"""Proximity graphs, hysteresis, Laplacians, spectra and connectivity (Sections 2.1, 2.3.1, 3.2)."""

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
from fleetctl.graph.spectra import gain_threshold, left_eigenvector, xi_eigenvalues, xi_matrix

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
    "gain_threshold",
    "left_eigenvector",
    "xi_eigenvalues",
    "xi_matrix",
]
