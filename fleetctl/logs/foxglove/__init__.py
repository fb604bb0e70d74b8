"""Foxglove channels of a fleet: one mapping from fleetctl's data to Foxglove's schemas.

The same channels are written live by ``fleetctl run --foxglove`` (WebSocket server,
:mod:`fleetctl.runtime.foxglove_live`) and to MCAP files by ``fleetctl replay LOG --export
FILE.mcap`` and ``fleetctl sim MISSION --export FILE.mcap`` (:func:`export_replay`,
:func:`export_sim`), so the layout ``docs/foxglove/fleetctl.json`` opens any of them.

Channels (agent k = 1..N in mission order; frame ``mission`` = the mission frame, ENU, metres):

===============================  =====================  ========================================
topic                            schema                 content
===============================  =====================  ========================================
``/vehicle/{k}/location``        foxglove.LocationFix   latitude, longitude, altitude [m AMSL]
                                                        from the mission ENU position and the
                                                        mission frame's geodetic origin
                                                        (:func:`fleetctl.link.frames.mission_to_geo`),
                                                        velocity (ENU m/s), heading
``/vehicle/{k}/pose``            foxglove.PoseInFrame   position (ENU) and orientation (the
                                                        vehicle's attitude when logged, else the
                                                        heading of its velocity)
``/vehicle/{k}/control``         JSON                   ``u`` (the law's input, ENU 3-vector
                                                        [N]), ``u_norm``, ``u_bound`` (û_i),
                                                        ``u_ratio``, ``setpoint`` (what was sent:
                                                        velocity [m/s] or acceleration [m/s²],
                                                        ENU), ``setpoint_kind``
``/fleet/scene``                 foxglove.SceneUpdate   the proximity graph's edges (lines), each
                                                        vehicle (sphere of diameter
                                                        ``min_separation``, label, velocity
                                                        arrow over 1 s), the leader, obstacles
``/fleet/metrics``               JSON                   ``n_alive``, ``n_edges``,
                                                        ``min_separation`` (3-D [m]), ``lambda2``,
                                                        ``connected``, ``velocity_spread``,
                                                        ``max_u_ratio``, and ``vehicles``:
                                                        ``[{label, u_ratio, u_norm, speed}]`` (one
                                                        plot series per vehicle)
===============================  =====================  ========================================

Channel metadata: ``agent`` (k), ``sysid`` and ``link`` when known. Message times
(``log_time`` and the messages' ``timestamp``) are nanoseconds: wall time for ``run``, the
log's times for ``replay`` (epoch seconds for tlogs), mission time from 0 for ``sim``.

``foxglove-sdk`` is imported when a channel set is built (a missing or broken install is one
line, :class:`~fleetctl.errors.FleetctlError`).
"""

from fleetctl.logs.foxglove.common import (  # noqa: F401
    DEFAULT_ORIGIN, FRAME, METRICS_TOPIC, SCENE_TOPIC, _fox, control_topic, heading_quaternions,
    lambda2, location_topic, pose_topic, proximity_edges, unique_edges)
from fleetctl.logs.foxglove.channels import FleetChannels, FleetFrame  # noqa: F401
from fleetctl.logs.foxglove.export import McapExport, ReplayExport, export_sim  # noqa: F401
from fleetctl.logs.foxglove.layout import exported_layout, layout  # noqa: F401
