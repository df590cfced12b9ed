"""Detections as an MCAP file that Foxglove shows: one ``foxglove.SceneUpdate`` a scan.

Written with `mcap <https://pypi.org/project/mcap/>`_ (pure Python; ``pip install 'delis[mcap]'``)
as JSON messages with a JSON Schema, an encoding Foxglove reads natively (the schema name
``foxglove.SceneUpdate`` is what it recognises). Each scan's update first deletes every entity
of the previous scan, then adds one entity per cluster:

* a cube: the box centre, its yaw as a quaternion about z, its size ``l w h`` along the box's own
  x y z, coloured by class (Car blue, Pedestrian red, Cyclist orange, Misc translucent grey);
* a text above it: ``Car 0.93`` (class and score), ``#7`` added where the cluster is tracked;
* metadata (shown when the entity is picked): ``class``, ``score``, ``track``, ``cluster``,
  ``n_points``, ``frame``.

An entity's id is ``track/<id>`` where tracked (Foxglove then keeps one object across scans),
else ``<frame>/<cluster>``. Coordinates are the Velodyne frame's, in the ``frame_id`` given (a
ROS bag's own PointCloud2 frame, so that the boxes sit on the cloud when both files are open).
Log times are the scans' stamps (a ROS bag's; a raw drive's ``velodyne_points/timestamps.txt``),
else 0.1 s apart from 0 (KITTI's 10 Hz).

The file is written to a temporary name and renamed on :meth:`DetectionsMcap.close`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from typing import Iterable, Sequence

import numpy as np

from ..errors import OutputExistsError, require

__all__ = ["CLASS_COLORS", "DetectionsMcap", "SCHEMA_NAME", "TOPIC", "scene_update", "write_detections_mcap"]

SCHEMA_NAME = "foxglove.SceneUpdate"
TOPIC = "/delis/detections"
#: RGBA per class; other names (unclassified clusters) take "cluster".
CLASS_COLORS = {"Car": (0.20, 0.55, 1.00, 0.45), "Pedestrian": (1.00, 0.25, 0.25, 0.55),
                "Cyclist": (1.00, 0.65, 0.10, 0.55), "Misc": (0.60, 0.60, 0.60, 0.12),
                "cluster": (0.30, 0.90, 0.40, 0.30)}
_SCAN_PERIOD_NS = 100_000_000


def _schema() -> dict:
    """The JSON Schema of the parts of foxglove.SceneUpdate written here (cubes, texts, metadata,
    deletions), with Foxglove's field names and types."""
    num = {"type": "number"}

    def obj(props: dict, required=None) -> dict:
        return {"type": "object", "properties": props, "required": list(props) if required is None else required}

    def ref(name: str) -> dict:
        return {"$ref": f"#/$defs/{name}"}

    def array(name: str | None = None) -> dict:   # primitives not written here: arrays of objects, left empty
        return {"type": "array", "items": ref(name) if name else {"type": "object"}}

    time = obj({"sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
    string, boolean = {"type": "string"}, {"type": "boolean"}
    entity = obj({"timestamp": ref("Time"), "frame_id": string, "id": string, "lifetime": ref("Time"),
                  "frame_locked": boolean, "metadata": array("KeyValuePair"), "arrows": array(),
                  "cubes": array("CubePrimitive"), "spheres": array(), "cylinders": array(), "lines": array(),
                  "triangles": array(), "texts": array("TextPrimitive"), "models": array()})
    defs = {"Time": time, "Vector3": obj({"x": num, "y": num, "z": num}),
            "Quaternion": obj({"x": num, "y": num, "z": num, "w": num}),
            "Color": obj({"r": num, "g": num, "b": num, "a": num}),
            "Pose": obj({"position": ref("Vector3"), "orientation": ref("Quaternion")}),
            "CubePrimitive": obj({"pose": ref("Pose"), "size": ref("Vector3"), "color": ref("Color")}),
            "TextPrimitive": obj({"pose": ref("Pose"), "billboard": boolean, "font_size": num,
                                  "scale_invariant": boolean, "color": ref("Color"), "text": string}),
            "KeyValuePair": obj({"key": string, "value": string}), "SceneEntity": entity,
            "SceneEntityDeletion": obj({"timestamp": ref("Time"),
                                        "type": {"type": "integer", "description": "0 MATCHING_ID, 1 ALL"},
                                        "id": string})}
    out = obj({"deletions": array("SceneEntityDeletion"), "entities": array("SceneEntity")})
    return {"title": SCHEMA_NAME, "$defs": defs, **out}


def _time(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _color(rgba) -> dict:
    return dict(zip("rgba", (float(c) for c in rgba)))


def scene_update(segs, stamp_ns: int, frame_id: str = "velodyne", track_ids: Sequence[int] | None = None,
                 min_score: float = 0.0) -> dict:
    """One scan's :class:`~delis.clusters.Segments` -> a foxglove.SceneUpdate as a dict (see the
    module docstring). ``track_ids``: (K,) int, -1 = not tracked; clusters scoring under
    ``min_score`` are left out."""
    K = len(segs)
    boxes = np.asarray(segs.boxes, dtype=np.float64).reshape(-1, 7)
    if segs.classified:
        names = [str(n) for n in np.asarray(segs.class_names)[np.asarray(segs.class_ids)]]
        scores = np.asarray(segs.scores, dtype=np.float64)
    else:
        names, scores = ["cluster"] * K, None
    tracks = None if track_ids is None else np.asarray(track_ids).reshape(-1)
    if tracks is not None and len(tracks) != K:
        raise ValueError(f"{len(tracks)} track ids for {K} clusters")
    t = _time(stamp_ns)
    entities = []
    for k in range(K):
        if scores is not None and scores[k] < min_score:
            continue
        x, y, z, l, w, h, yaw = (float(v) for v in boxes[k])
        tid = int(tracks[k]) if tracks is not None and tracks[k] >= 0 else None
        orient = {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}
        label = names[k] + ("" if scores is None else f" {scores[k]:.2f}") + ("" if tid is None else f" #{tid}")
        rgba = CLASS_COLORS.get(names[k], CLASS_COLORS["cluster"])
        meta = {"class": names[k], "cluster": str(k), "n_points": str(int(segs.n_points[k])), "frame": segs.frame}
        if scores is not None:
            meta["score"] = f"{scores[k]:.4f}"
        if tid is not None:
            meta["track"] = str(tid)
        entities.append({
            "timestamp": t, "frame_id": frame_id, "id": f"track/{tid}" if tid is not None else f"{segs.frame}/{k}",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
            "metadata": [{"key": a, "value": b} for a, b in meta.items()],
            "cubes": [{"pose": {"position": {"x": x, "y": y, "z": z}, "orientation": orient},
                       "size": {"x": l, "y": w, "z": h}, "color": _color(rgba)}],
            "texts": [{"pose": {"position": {"x": x, "y": y, "z": z + h / 2 + 0.3},
                                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                       "billboard": True, "font_size": 14.0, "scale_invariant": True,
                       "color": _color(rgba[:3] + (1.0,)), "text": label}],
            "arrows": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [], "models": []})
    return {"deletions": [{"timestamp": t, "type": 1, "id": ""}], "entities": entities}


class DetectionsMcap:
    """An MCAP file of detections, one scan at a time: ``add(segs, stamp_ns=None, track_ids=None)``,
    then ``close()`` (or use it as a context manager). ``path`` must not exist unless ``overwrite``."""

    def __init__(self, path: str | os.PathLike, overwrite: bool = False, frame_id: str = "velodyne",
                 topic: str = TOPIC, min_score: float = 0.0):
        from .writers import file_mode

        writer_mod = require("mcap.writer", "mcap", "writing detections to an MCAP file")
        self.path, self.overwrite = os.fspath(path), overwrite
        if os.path.exists(self.path) and not overwrite:
            raise OutputExistsError("output exists; pass --overwrite to replace it", self.path)
        folder = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(folder, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(self.path) + ".", suffix=".part")
        os.fchmod(fd, file_mode())   # as a plain open() under the umask (mkstemp's files are 0600)
        self._f = os.fdopen(fd, "wb")
        self._w = writer_mod.Writer(self._f)
        self._w.start(profile="", library="delis")
        schema = self._w.register_schema(SCHEMA_NAME, "jsonschema", json.dumps(_schema()).encode())
        self._channel = self._w.register_channel(topic, "json", schema)
        self.frame_id, self.min_score = frame_id, min_score
        self.scans = 0
        self._last = -1

    def add(self, segs, stamp_ns: int | None = None, track_ids: Sequence[int] | None = None,
            frame_id: str | None = None) -> None:
        """One scan's Segments (classified or not); ``stamp_ns`` None: 0.1 s after the previous scan."""
        if stamp_ns is None:
            stamp_ns = self._last + _SCAN_PERIOD_NS if self._last >= 0 else 0
        msg = scene_update(segs, stamp_ns, frame_id or self.frame_id, track_ids, self.min_score)
        self._w.add_message(self._channel, log_time=int(stamp_ns), publish_time=int(stamp_ns),
                            data=json.dumps(msg, separators=(",", ":")).encode(), sequence=self.scans)
        self.scans += 1
        self._last = int(stamp_ns)

    def close(self) -> None:
        """Finish the file (summary and index) and move it into place."""
        if self._f is None:
            return
        try:
            self._w.finish()
            self._f.close()
            if not self.overwrite and os.path.exists(self.path):
                raise OutputExistsError("output appeared while writing; not replaced", self.path)
            os.replace(self._tmp, self.path)
        except BaseException:
            self._f.close()
            os.unlink(self._tmp)
            raise
        finally:
            self._f = None

    def abort(self) -> None:
        """Drop the file being written (nothing is left at ``path``)."""
        if self._f is not None:
            self._f.close()
            self._f = None
            os.unlink(self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.close()
        else:
            self.abort()
        return False


def write_detections_mcap(path, results: Iterable, stamps_ns: Iterable[int | None] | None = None,
                          track_ids: Iterable[Sequence[int] | None] | None = None, frame_id: str = "velodyne",
                          overwrite: bool = False, min_score: float = 0.0) -> int:
    """Write per-scan results (:class:`~delis.clusters.Segments`, with boxes (K, 7) ``x y z l w h
    yaw`` in the Velodyne frame, class names and scores once classified) to ``path`` as an MCAP
    for Foxglove; ``stamps_ns`` and ``track_ids`` (per scan, (K,) int, -1 untracked) are
    optional. Returns the number of scans written."""
    results = list(results)
    stamps = [None] * len(results) if stamps_ns is None else list(stamps_ns)
    tracks = [None] * len(results) if track_ids is None else list(track_ids)
    if not len(stamps) == len(tracks) == len(results):
        raise ValueError(f"{len(results)} results, {len(stamps)} stamps and {len(tracks)} track id lists")
    with DetectionsMcap(path, overwrite=overwrite, frame_id=frame_id, min_score=min_score) as w:
        for segs, s, t in zip(results, stamps, tracks):
            w.add(segs, s, t)
    return w.scans
