"""Mission schema, loading, validation and overrides (see README "Mission format")."""

from fleetctl.mission.loader import Mission, load_mission, mission_from_dict

__all__ = ["Mission", "load_mission", "mission_from_dict"]
