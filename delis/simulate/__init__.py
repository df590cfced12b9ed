"""Synthetic street scenes seen by a simulated Velodyne HDL-64E, written as KITTI object folders.

``simulate(out, scenes, seed)`` writes ``velodyne/``, ``label_2/``, ``calib/`` and ``labels/``
(SemanticKITTI per-point labels) with exact ground truth; see :mod:`delis.simulate.writer`.
"""

from .config import SceneConfig, SensorConfig  # noqa: F401
