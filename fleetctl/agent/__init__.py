"""Decentralised flight: ``fleetctl agent`` (one process per vehicle, the law evaluated for its
own row on what its radio hears) and ``fleetctl run --decentralized`` (the launcher and a
listen-only ground monitor). See docs/DESIGN.md "Decentralised flight".

Modules: :mod:`~fleetctl.agent.swarm` (the broadcast's MAVLink encoding and the radio socket),
:mod:`~fleetctl.agent.neighbours` (what an agent heard, the neighbour timeout, Definition 3.2
for one row), :mod:`~fleetctl.agent.rowlaw` (one row of the mission's law),
:mod:`~fleetctl.agent.flight` (the agent's phases), :mod:`~fleetctl.agent.monitor` (the
ground monitor), :mod:`~fleetctl.agent.launch` (``run --decentralized``).
"""
