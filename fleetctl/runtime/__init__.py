"""The outer loop of ``fleetctl run``: lifecycle, safety policies, watchdog, clocks, live view."""
