"""Foxglove layouts for bulletdrive recordings: an Image panel (camera with the ImageAnnotations overlay), a
3D panel (TF tree, ground-truth lane lines in world, estimated ego lines in base_link) and plots of the
estimated vs true Δ and κ. The shipped files ``replay/foxglove/drive.json`` (``drive --record``) and
``replay/foxglove/replay.json`` (replay's ``annotated.mcap``) are :func:`foxglove_layout` written out by
:func:`write_shipped_layouts`; open a recording in Foxglove, then Layouts -> Import from file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bulletdrive.replay.record import Topics


def foxglove_layout(topics: Topics, video: bool = False, title: str = "bulletdrive") -> dict[str, Any]:
    """The layout dict for a recording written with ``topics`` (``video``: camera as CompressedVideo)."""
    image = topics.video if video else topics.image
    plot_common = {"showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
                   "legendDisplay": "floating", "isSynced": True, "xAxisVal": "timestamp"}

    def path(topic: str, field: str, label: str, color: str) -> dict[str, Any]:
        return {"value": f"{topic}.{field}", "enabled": True, "timestampMethod": "receiveTime",
                "label": label, "color": color}

    return {
        "configById": {
            "Image!bd-camera": {
                "imageMode": {
                    "imageTopic": image,
                    "calibrationTopic": topics.camera_info,
                    "annotations": {topics.annotations: {"visible": True}},
                },
                "cameraState": {},
                "foxglovePanelTitle": f"{title}: camera + estimate",
            },
            "3D!bd-scene": {
                "followTf": topics.vehicle_frame,
                "followMode": "follow-pose",
                "scene": {"transforms": {"showLabel": True}},
                "topics": {topics.lane_lines: {"visible": True}, topics.estimate_lines: {"visible": True}},
                "layers": {"grid": {"layerId": "foxglove.Grid", "visible": True, "frameId": topics.vehicle_frame,
                                    "size": 60, "divisions": 30}},
                "cameraState": {"distance": 40, "perspective": True, "phi": 50, "thetaOffset": 0,
                                "targetOffset": [15, 0, 0]},
                "foxglovePanelTitle": "3D: lane lines (world), estimate (base_link)",
            },
            "Plot!bd-offset": {
                **plot_common,
                "paths": [path(topics.estimate, "offset_m", "Δ estimated [m]", "#2ca02c"),
                          path(topics.ground_truth, "offset_m", "Δ true [m]", "#d62728")],
                "foxglovePanelTitle": "lateral offset Δ [m]",
            },
            "Plot!bd-curvature": {
                **plot_common,
                "paths": [path(topics.estimate, "curvature_1pm", "κ estimated [1/m]", "#2ca02c"),
                          path(topics.ground_truth, "curvature_1pm", "κ true [1/m]", "#d62728")],
                "foxglovePanelTitle": "curvature κ [1/m]",
            },
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row",
            "first": "Image!bd-camera",
            "second": {
                "direction": "column",
                "first": "3D!bd-scene",
                "second": {"direction": "row", "first": "Plot!bd-offset", "second": "Plot!bd-curvature"},
                "splitPercentage": 55,
            },
            "splitPercentage": 50,
        },
    }


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """Every topic a layout names (image, calibration and annotation topics, 3D topics, plot paths)."""
    out: set[str] = set()
    for cfg in layout["configById"].values():
        im = cfg.get("imageMode", {})
        out.update(t for t in (im.get("imageTopic"), im.get("calibrationTopic")) if t)
        out.update(im.get("annotations", {}))
        out.update(cfg.get("topics", {}))
        for p in cfg.get("paths", []):
            out.add(p["value"].split(".", 1)[0])
    return out


def shipped_layouts() -> dict[str, dict[str, Any]]:
    """File name -> layout of the layouts shipped in ``replay/foxglove/``."""
    from bulletdrive.replay.replay import ANNOTATED_TOPICS

    return {"drive.json": foxglove_layout(Topics(), title="drive --record"),
            "replay.json": foxglove_layout(ANNOTATED_TOPICS, title="replay annotated.mcap")}


def write_shipped_layouts(folder: str | Path) -> list[Path]:
    """Write :func:`shipped_layouts` into ``folder`` (``python -m bulletdrive.replay.layout``)."""
    import json

    from bulletdrive.io import atomic_write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, layout in shipped_layouts().items():
        atomic_write_text(folder / name, json.dumps(layout, indent=2, ensure_ascii=False) + "\n")
        out.append(folder / name)
    return out


if __name__ == "__main__":
    from bulletdrive.resources import resource_dir

    for p in write_shipped_layouts(resource_dir("replay") / "foxglove"):
        print(p)
