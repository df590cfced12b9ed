"""The order of the stages, and nothing else.

scan -> ground -> crop -> segment -> clusters -> context (:func:`segment_scan`: ``delis segment``),
then classification -> boxes (:func:`classify_segments`: ``delis classify``); :func:`detect` is
both (``delis run``, ``Detector.detect``). The stages themselves live in their modules; the
command line and :class:`delis.Detector` call these functions and nothing in between.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from .boxes import BoxConfig, cluster_ground, fit_named_boxes
from .clusters import build_segments
from .config import PipelineConfig
from .context import context_features
from .crop import crop_points
from .errors import InputError
from .geometry import float32_rows
from .ground import ground_mask, mount_offset, mounting
from .io.base import Scan
from .io.segments import Segments
from .segment import segment


class NonFiniteWarning(UserWarning):
    """A scan held NaN or inf coordinates, or points beyond :data:`MAX_REACH`; those points were
    dropped (labels -1)."""


class MountingWarning(UserWarning):
    """A scan's road lies farther from ``profile_height`` (1.73 m) below the sensor than
    ``mount_tolerance``: the sensor is mounted at another height (or the frame is not the
    sensor's). The scan was shifted in z inside delis; its outputs stay in the scan's frame."""


class UnitsWarning(UserWarning):
    """Almost every point of a scan lies beyond the range limit, or within 1 m of the sensor: the
    coordinates are likely not in metres."""


#: share of a scan's points beyond the range limit (or within 1 m) that asks whether it is in metres
UNITS_SHARE = 0.95

#: Metres: no LiDAR sees farther (the longest-range ones reach some 500 m). A coordinate beyond it
#: is a corrupt point (a flipped byte gives 1e38) or another unit; it is dropped, so that no stage
#: sizes a grid from it.
MAX_REACH = 1000.0


def segment_scan(scan: Scan, cfg: PipelineConfig = PipelineConfig(), timings: dict | None = None) -> Segments:
    """Segment one scan. Returns :class:`Segments` with labels for every point of ``scan.points``.

    Points with NaN or inf coordinates are dropped with a :class:`NonFiniteWarning` naming the
    file; a scan with no finite point is an :class:`InputError`. ``timings``, when given, gets
    the seconds spent in each stage.

    The road's height under the sensor is found in the scan (:func:`delis.ground.mounting`), or
    given by ``cfg.ground.sensor_height``; the stages up to the context see the scan shifted in z
    by :func:`delis.ground.mount_offset`, so that the road lies ``profile_height`` (1.73 m) below
    the sensor and every height they assume holds (with a :class:`MountingWarning` when a found
    height lies more than ``cfg.ground.mount_tolerance`` from it). The clusters' centroids, boxes
    and points stay in the scan's frame, and ``z_offset`` records the shift for the classifier. A
    scan almost all beyond ``cfg.crop.max_range`` or within 1 m gets a :class:`UnitsWarning`.
    """
    t0 = time.perf_counter()
    pts = scan.points
    found = mounting(pts, cfg.crop.max_range)
    dz = mount_offset(cfg.ground, found.height)
    finite, n_bad, shifted = _finite_shifted(pts, dz)
    if n_bad:
        n_nan = int(len(pts) - (np.isfinite(pts[:, 0]) & np.isfinite(pts[:, 1]) & np.isfinite(pts[:, 2])).sum())
        what = [f"{n_nan} points with NaN or inf coordinates"] if n_nan else []
        if n_bad > n_nan:
            what.append(f"{n_bad - n_nan} points beyond {MAX_REACH:.0f} m of the sensor, farther than any "
                        f"LiDAR sees (corrupt, or not in metres?)")
        if n_nan == len(pts):
            raise InputError("every point has a NaN or inf coordinate", scan.path)
        warnings.warn(f"{scan.path}: dropped " + " and ".join(what), NonFiniteWarning, stacklevel=2)
    _check_units(found, cfg.crop.max_range, scan.path)
    if dz and cfg.ground.sensor_height == "auto" and abs(dz) > cfg.ground.mount_tolerance:
        warnings.warn(f"{scan.path}: the road lies {found.height:.2f} m below the sensor, not the "
                      f"{cfg.ground.profile_height:.2f} m the defaults assume (mounting height?); its heights "
                      f"were shifted by {dz:+.2f} m inside delis, the outputs stay in the scan's frame "
                      f"(--sensor-height sets the height)", MountingWarning, stacklevel=2)
    p = shifted if n_bad == 0 else shifted[finite]
    t1 = time.perf_counter()
    gmask = ground_mask(p, cfg.ground)
    t2 = time.perf_counter()
    kept, xyz = crop_points(p, gmask, cfg.crop, scan.calib, scan.path)
    if n_bad:
        kept = np.flatnonzero(finite)[kept]
    t3 = time.perf_counter()
    sub = segment(xyz, cfg.segment)
    t4 = time.perf_counter()
    labels = np.full(len(pts), -1, dtype=np.int32)
    labels[kept] = sub
    segs = build_segments(pts, labels, cfg.sample, seed=cfg.seed)
    t5 = time.perf_counter()
    if n_bad:
        ground = np.zeros(len(pts), bool)
        ground[finite] = gmask
    else:
        ground = gmask
    segs.context = context_features(shifted, segs.labels, ground, cfg.context, n_clusters=len(segs))
    if dz:
        segs.z_offset = np.float64(dz)
    t6 = time.perf_counter()
    segs.frame, segs.source = scan.frame, scan.path
    if scan.calib is not None:
        segs.calib_P2 = scan.calib.P2
        segs.calib_R0_rect = scan.calib.R0_rect
        segs.calib_Tr_velo_to_cam = scan.calib.Tr_velo_to_cam
    if timings is not None:
        for k, v in (("finite", t1 - t0), ("ground", t2 - t1), ("crop", t3 - t2), ("segment", t4 - t3),
                     ("clusters", t5 - t4), ("context", t6 - t5)):
            timings[k] = timings.get(k, 0.0) + v
    return segs


def _finite_shifted(pts: np.ndarray, dz: float):
    """(finite (N,) bool, how many are not, the points with ``dz`` added to z): finite where |x|,
    |y| and |z| are at most :data:`MAX_REACH` (False for NaN and inf too); the shifted points are
    a copy (``pts`` itself when dz is 0). Compiled in one pass for float32 points
    (``delis._native.finite_shift``); :func:`_finite_shifted_numpy` is its definition."""
    if float32_rows(pts):
        from ._native import finite_shift

        finite = np.empty(len(pts), bool)
        shifted = np.empty_like(pts) if dz else None
        n_bad = finite_shift(pts, MAX_REACH, float(dz), finite.view(np.uint8), shifted)
        return finite, n_bad, pts if shifted is None else shifted
    return _finite_shifted_numpy(pts, dz)


def _finite_shifted_numpy(pts: np.ndarray, dz: float):
    """:func:`_finite_shifted` in numpy."""
    # per column: some 20x faster than np.isfinite(pts[:, :3]).all(axis=1) on the strided view
    finite = (np.abs(pts[:, 0]) <= MAX_REACH) & (np.abs(pts[:, 1]) <= MAX_REACH) & (np.abs(pts[:, 2]) <= MAX_REACH)
    shifted = pts
    if dz:
        shifted = np.array(pts, dtype=np.result_type(pts.dtype, np.float32))
        shifted[:, 2] += dz
    return finite, int(len(pts) - finite.sum()), shifted


def _check_units(found, max_range: float, path) -> None:
    """A :class:`UnitsWarning` when almost every point lies beyond ``max_range`` or within 1 m."""
    for share, where, unit in ((found.far_share, f"beyond {max_range:g} m of", "millimetres or centimetres"),
                               (found.near_share, "within 1 m of", "kilometres")):
        if share >= UNITS_SHARE:
            warnings.warn(f"{path}: {share:.0%} of the points lie {where} the sensor; are the coordinates in "
                          f"metres (not {unit}?)", UnitsWarning, stacklevel=3)


def name_clusters(segments: Segments, classifier) -> Segments:
    """The classification stage: fill ``class_names`` (C,), ``class_ids`` (K,) int32, ``scores``
    (K,) float32 (the class probability) and ``class_scores`` (K, C) float32 of ``segments`` (in
    place; returned) with ``classifier`` (a :class:`delis.classify.classifier.Classifier`).

    The classifier sees ``raw_points`` (metres): normalised for the network, with their
    extents as the size features, and ``context`` (the clusters' scan context) where the
    segments carry it and the model takes it. Resampled clusters of another size than the model's
    ``n_points`` are resampled again. With a shape model (``classifier.shape``, the default) its
    probabilities are combined with the network's
    (:meth:`~delis.classify.classifier.Classifier.predict_segments`).
    """
    probs = classifier.predict_segments(segments)
    segments.class_names = np.array(classifier.classes)
    segments.class_scores = probs.astype(np.float32)
    segments.class_ids = (probs.argmax(1) if len(probs) else np.zeros(0)).astype(np.int32)
    segments.scores = (probs.max(1) if len(probs) else np.zeros(0)).astype(np.float32)
    return segments


def box_clusters(segments: Segments, cfg: BoxConfig | None = None) -> Segments:
    """The boxes stage: give clusters named Car, Pedestrian or Cyclist the box of their class
    (:func:`delis.boxes.fit_named_boxes` with ``cfg``, default: heading by the L-shape search,
    extended to the class's learned size away from the sensor). ``boxes`` then holds those boxes
    and ``fitted_boxes`` (K, 7) the minimum-area boxes fitted to the points. Boxes placed before
    (``fitted_boxes`` set) are placed again from the fitted ones. In place; returned."""
    raw = np.asarray(segments.raw_points, dtype=np.float32)
    fitted = segments.fitted_boxes
    if fitted is None:
        fitted = np.asarray(segments.boxes, np.float32).reshape(-1, 7).copy()
    names = [str(segments.class_names[i]) for i in segments.class_ids]
    ground = cluster_ground(segments.context, fitted)
    segments.boxes = fit_named_boxes(raw, fitted, names, cfg or BoxConfig(), ground).astype(np.float32).reshape(-1, 7)
    segments.fitted_boxes = fitted
    return segments


def classify_segments(segments: Segments, classifier, complete: bool = True, boxes: BoxConfig | None = None) -> Segments:
    """Classification, then (``complete``) the boxes: :func:`name_clusters`, :func:`box_clusters`
    with ``boxes``. In place; returned."""
    name_clusters(segments, classifier)
    if complete:
        box_clusters(segments, boxes)
    return segments


def detect(scan: Scan, cfg: PipelineConfig, classifier, complete: bool = True, boxes: BoxConfig | None = None,
           timings: dict | None = None) -> Segments:
    """Every stage, scan to named boxes: :func:`segment_scan`, then :func:`classify_segments`."""
    return classify_segments(segment_scan(scan, cfg, timings), classifier, complete, boxes)
