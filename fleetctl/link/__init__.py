"""Vehicle links: the link interface, the pymavlink implementation and frames.py (the only
ENU <-> NED / origin conversion in fleetctl)."""
