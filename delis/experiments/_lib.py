"""Every delis function and constant that the experiments use, by name, in one table.

The experiments import the rest of delis only through this module (``from . import _lib as L``;
``L.segment_scan(...)``). A name is imported on first use (PEP 562), so that torch, scikit-learn
and hdbscan load only in the runs that need them. When a delis module moves, this table is the one
place to change.
"""

from __future__ import annotations

import importlib

_WHERE = {
    # input and output
    "open_input": "delis.io.readers", "read_tracklet_poses": "delis.io.raw", "RawDrive": "delis.io.raw",
    "atomic_write": "delis.io.writers", "velo_boxes_to_objects": "delis.io.kitti",
    "ClusterSet": "delis.io.clusterfile", "load_cluster_file": "delis.io.clusterfile",
    "DelisError": "delis.errors", "CLASSES": "delis.classes",
    # the pipeline's stages
    "PipelineConfig": "delis.pipeline", "segment_scan": "delis.pipeline", "ground_mask": "delis.ground",
    "crop_mask": "delis.crop", "segment_unfiltered": "delis.segment", "filter_clusters": "delis.segment",
    "SegmentConfig": "delis.segment", "N_CONTEXT": "delis.context", "CONTEXT_NAMES": "delis.context",
    "cluster_ground": "delis.boxes", "lshape_headings": "delis.boxes", "BoxConfig": "delis.boxes",
    "fit_named_boxes": "delis.boxes", "load_priors": "delis.boxes",
    # inference: the networks, the shape trees, the classifier
    "inputs_from_raw": "delis.classify.inputs", "make_inputs": "delis.classify.inputs",
    "PointNetConfig": "delis.classify.pointnet", "count_parameters": "delis.classify.pointnet",
    "FastPointNet": "delis.classify.fast", "Classifier": "delis.classify.classifier",
    "with_misc_prior": "delis.classify.classifier", "shape_features": "delis.classify.shape",
    "SHAPE_FEATURES": "delis.classify.shape", "combine": "delis.classify.shape",
    "pointnet_weights": "delis.classify.shape", "ShapeModel": "delis.classify.shape",
    "save_checkpoint": "delis.classify.checkpoint", "read_checkpoint": "delis.classify.checkpoint",
    "load_checkpoint": "delis.classify.checkpoint", "BUNDLED_MODEL": "delis.classify.checkpoint",
    "save_export": "delis.classify.numpy_net",
    # training: labels, training sets, fitting
    "gt_crops": "delis.evaluate.labelling", "label_clusters": "delis.evaluate.labelling",
    "object_classes": "delis.evaluate.labelling", "BACKGROUND": "delis.evaluate.labelling",
    "OBJECT": "delis.evaluate.labelling", "UNLABELLED": "delis.evaluate.labelling",
    "SEMANTIC_HARD": "delis.evaluate.labelling", "KIND_NAMES": "delis.evaluate.labelling",
    "load_data": "delis.train.dataset", "TrainConfig": "delis.train.network", "train_model": "delis.train.network",
    "split_train_val": "delis.train.network", "point_set_features": "delis.train.shape",
    "cluster_file_features": "delis.train.shape", "SHAPE_PARAMS": "delis.train.shape",
    "train_shape_model": "delis.train.shape", "fit_priors": "delis.train.box_priors",
    "complete_boxes": "delis.train.completion", "score_features": "delis.train.score", "SCORED": "delis.train.score",
    "select_score_model": "delis.train.score",
    # figures
    "SegEvalConfig": "delis.evaluate.segmentation", "match_objects": "delis.evaluate.segmentation",
    "object_point_sets": "delis.evaluate.segmentation", "diagnose_objects": "delis.evaluate.segmentation",
    "band_of": "delis.evaluate.segmentation", "BANDS": "delis.evaluate.segmentation",
    "FrameBoxes": "delis.evaluate.kitti_ap", "evaluate_kitti": "delis.evaluate.kitti_ap", "ap_json": "delis.evaluate.kitti_ap",
    "bev_iou_pairs": "delis.evaluate.iou", "iou3d_pairs": "delis.evaluate.iou", "velo_bev": "delis.evaluate.iou",
    "classification_figures": "delis.evaluate.report", "det_frame_boxes": "delis.evaluate.boxes",
    "gt_frame_boxes": "delis.evaluate.boxes", "ap_summary": "delis.evaluate.boxes", "pair_figures": "delis.evaluate.boxes",
    "box_table": "delis.evaluate.boxes", "format_box_table": "delis.evaluate.boxes",
    "format_miss_table": "delis.evaluate.boxes", "miss_stages": "delis.evaluate.boxes", "miss_table": "delis.evaluate.boxes",
    # tracking
    "Tracker": "delis.track.tracker", "oxts_poses": "delis.track.ego", "world_xy": "delis.track.ego",
    "evaluate_tracking": "delis.evaluate.tracking",
    "mot_cells": "delis.evaluate.tracking", "naming_cells": "delis.evaluate.tracking",
    # simulation
    "simulate": "delis.simulate.writer",
}

#: the source files whose bytes decide what a prepared scan holds (:func:`delis.experiments.prepare.stage_key`),
#: relative to the delis package
STAGE_SOURCES = ("segment/*.py", "ground.py", "crop.py", "clusters.py", "context.py", "pipeline.py", "sample.py",
                 "geometry.py", "evaluate/labelling.py", "evaluate/segmentation.py")


def __getattr__(name: str):
    try:
        module = _WHERE[name]
    except KeyError:
        raise AttributeError(f"delis.experiments._lib has no {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
