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

__all__ = [
    "Neighbours",
    "algebraic_connectivity",
    "has_spanning_tree",
    "is_connected",
    "is_strongly_connected",
    "laplacian",
    "proximity_neighbours",
]
