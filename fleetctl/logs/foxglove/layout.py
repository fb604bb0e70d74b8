"""The Foxglove layout of fleetctl's channels (``docs/foxglove/fleetctl.json`` is ``layout(10)``)."""

from __future__ import annotations

import json

from fleetctl.logs.foxglove.common import FRAME, METRICS_TOPIC, SCENE_TOPIC, control_topic, pose_topic


# ---------------------------------------------------------------------- layout
def layout(n_vehicles: int = 10) -> dict:
    """The Foxglove layout of these channels (``docs/foxglove/fleetctl.json`` is
    ``layout(10)``): a map of every ``/vehicle/*/location``, the 3-D scene in the mission
    frame, fleet plots (min separation, λ2, ‖u_i‖/û_i per vehicle from ``/fleet/metrics``),
    per-vehicle input norms against their bounds for the first ``n_vehicles``, and the raw
    metrics."""
    import foxglove.layouts as fl

    k = max(1, int(n_vehicles))
    def series(value, label, **kw):
        return fl.PlotSeries(value=value, label=label, enabled=True, timestamp_method="receiveTime", **kw)

    ctl = [series(f"{control_topic(i)}.u_norm", f"‖u‖ {i}") for i in range(1, k + 1)]
    ctl += [series(f"{control_topic(i)}.u_bound", f"û {i}", line_style="dashed") for i in range(1, k + 1)]
    scene = fl.ThreeDeePanel(title="fleet (mission frame, ENU)", config=fl.ThreeDeeConfig(
        follow_tf=FRAME, fixed_frame=FRAME,
        topics={SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                **{pose_topic(i): fl.BaseRendererPoseTopicSettings(visible=True) for i in range(1, k + 1)}},
        camera_state=fl.ThreeDeeCameraState(distance=40.0, perspective=True, phi=45.0, theta_offset=45.0)))
    mp = fl.MapPanel(title="fleet on the map", config=fl.MapConfig(layer="map", zoom_level=19.0))
    fleet_plot = fl.PlotPanel(title="separation and connectivity", config=fl.PlotConfig(paths=[
        series(f"{METRICS_TOPIC}.min_separation", "min separation [m]"),
        series(f"{METRICS_TOPIC}.lambda2", "λ2"),
        series(f"{METRICS_TOPIC}.velocity_spread", "velocity spread [m/s]"),
    ], show_legend=True))
    ratio_plot = fl.PlotPanel(title="‖u_i‖ / û_i per vehicle (bound = 1)", config=fl.PlotConfig(paths=[
        series(f"{METRICS_TOPIC}.vehicles", "u_ratio", dynamic_label_field="label", dynamic_value_field="u_ratio"),
    ], show_legend=True, max_y_value=1.2, min_y_value=0.0))
    inputs_plot = fl.PlotPanel(title="input norms and bounds [N]", config=fl.PlotConfig(paths=ctl, show_legend=True))
    raw = fl.RawMessagesPanel(title="fleet metrics", config=fl.RawMessagesConfig(topic_path=METRICS_TOPIC))
    lay = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=mp)])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=fleet_plot), fl.SplitItem(proportion=1, content=ratio_plot),
            fl.SplitItem(proportion=1, content=inputs_plot), fl.SplitItem(proportion=1, content=raw)])),
    ]))
    return exported_layout(json.loads(lay.to_json()))


#: the SDK's panel types -> the panel ids of layouts the Foxglove app exports (and imports)
_PANEL_IDS = {"ThreeDee": "3D", "Map": "map", "Plot": "Plot", "RawMessages": "RawMessages"}


def exported_layout(sdk: dict) -> dict:
    """A layout built with ``foxglove.layouts`` (``{"version", "content"}``) in the form the
    Foxglove app exports and imports from a file (Layouts > Import from file...):
    ``configById`` (panel id -> config, title as ``foxglovePanelTitle``) and ``layout``, a
    binary split tree (``first``, ``second``, ``direction``, ``splitPercentage``)."""
    config: dict = {}

    def node(c):
        if c["type"] == "panel":
            pid = f"{_PANEL_IDS.get(c['panelType'], c['panelType'])}!fleetctl{len(config) + 1}"
            cfg = dict(c.get("config") or {})
            if c.get("title"):
                cfg["foxglovePanelTitle"] = c["title"]
            config[pid] = cfg
            return pid
        items = c["items"]
        if len(items) == 1:
            return node(items[0]["content"])
        first = node(items[0]["content"])
        rest = node({"type": "split", "direction": c["direction"], "items": items[1:]})
        total = sum(float(it.get("proportion", 1)) for it in items)
        return {"first": first, "second": rest, "direction": c["direction"],
                "splitPercentage": round(100.0 * float(items[0].get("proportion", 1)) / total, 4)}

    tree = node(sdk["content"])
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
            "layout": tree}
