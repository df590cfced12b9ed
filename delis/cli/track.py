"""``delis track``: segment, classify and track every cluster across the scans of a sequence."""

from __future__ import annotations

import dataclasses
import os
import sys

import click

from ._common import (Batch, batch_options, class_counts, classifier_options, item_name, load_scan, parallel_options,
                      refuse_stdout, scan_items, scan_outputs, segment_options, topic_option)

#: the folder under --out that holds the KITTI tracking result files (TrackEval's tracker ``data/``)
TRACKING_DIR = "kitti_tracking"


def sequence_key(item) -> tuple:
    """(dataset id, sequence name) of a (dataset, index) item: the scans that are tracked together."""
    ds, i = item
    seq = ds.sequence_of(i) if hasattr(ds, "sequence_of") else None
    return id(ds), seq


def sequence_name(item) -> str:
    from ..io.tracking import sequence_name as name

    return name(*item)


def frame_number(item, position: int) -> int:
    from ..io.tracking import frame_number as number

    return number(*item, position)


@click.command("track")
@click.argument("inputs", nargs=-1, required=True, metavar="INPUT...")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Directory for <frame>.npz (clusters, classes, track_ids), <frame>.txt (KITTI label "
                   "format, where the scan has a calib) and kitti_tracking/<sequence>.txt (KITTI tracking "
                   "format, what TrackEval reads). Without it only the JSON Lines are written.")
@click.option("--jsonl/--no-jsonl", default=True, show_default=True,
              help="One JSON object per cluster (with class, score and track_id) on stdout.")
@click.option("--mcap", "mcap_path", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="Also write the detections to FILE, an MCAP that Foxglove shows (boxes, classes, scores, "
                   "track ids: one foxglove.SceneUpdate a scan; with --offline the tracks' final classes; "
                   "pip install 'delis[mcap]').")
@click.option("--offline", is_flag=True,
              help="Name each track from all of its scans (the outputs are written when its sequence "
                   "ends); without it, from its scans so far, as a car driving would.")
@click.option("--odometry", type=click.Choice(["auto", "oxts", "clusters", "kiss-icp", "none"]), default="auto",
              show_default=True,
              help="Ego motion: auto = the drive's oxts where it has them, else clusters: each scan's small "
                   "compact clusters (poles, trunks) aligned with the last scan's, under a millisecond; "
                   "kiss-icp estimates it from the points (pip install 'delis[odometry]'; slower than 10 Hz); "
                   "none = track in the sensor frame.")
@click.option("--shape-file", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A shape model file to use instead of the bundled one (e.g. trees trained without the "
                   "drive being evaluated: scripts/bench/train_shape_heldout.py).")
@topic_option
@classifier_options
@segment_options
@batch_options
@parallel_options
def command(inputs, out, jsonl, mcap_path, offline, odometry, shape_file, topic, model_path, threads, complete_boxes, shape_model, misc_bias,
            min_score, kitti_misc, overwrite, skip_existing, keep_going, jobs, executor, ray_address, **opts):
    """Find, name and track the objects of a sequence of scans, in time order.

    Every cluster gets a track id (a constant-velocity Kalman filter per track, Hungarian
    matching on box centres), and the class of its track: from the track's scans so far, or
    with --offline from the whole track. INPUT is a KITTI tracking root (training/), one of its
    sequences (training/velodyne/0000, or training#0000), a raw drive, or any input of `delis
    run` (its scans taken as one sequence, in the order given). docs/tracking.md has the details.

    \b
    Examples:
      delis track kitti/tracking/training#0000 --out tracks/ --no-jsonl
      delis eval --gt kitti/tracking/training#0000 --pred tracks/
      delis track kitti/raw/2011_09_26/2011_09_26_drive_0001_sync --out tracks/ --offline
    """
    if skip_existing:
        raise click.UsageError("--skip-existing would leave holes in the tracks; use --overwrite or a new --out")
    if out is None and not jsonl and mcap_path is None:
        raise click.UsageError("nothing to write: give --out or --mcap, or leave --jsonl on")
    refuse_stdout(out)
    from ..api import Detector
    from ..batch import RunTask, DeferInterrupt, add_to_mcap, detections_mcap
    from ..errors import ConfigError
    from ..io.segments import read_segments
    from ..io.tracking import write_tracking
    from ..io.writers import check_writable, write_classified, write_jsonl
    from ..track import SequenceTracker, rename
    from ..track.ego import EgoMotion
    from .run import check_model_path

    check_model_path(model_path)
    if shape_file is not None and not shape_model:
        raise click.UsageError("--shape-file and --no-shape-model exclude each other")
    det = Detector(model_path, threads=threads, misc_bias=misc_bias, complete_boxes=complete_boxes,
                   shape_model=shape_file or shape_model, **opts)
    items = scan_items(inputs, topic=topic)
    names = {}
    for it in items:
        names.setdefault(sequence_key(it), sequence_name(it))
    if len(set(names.values())) != len(names):
        raise ConfigError("two inputs have sequences of the same name; give them in separate runs")
    if out is not None:
        for n in names.values():
            check_writable(os.path.join(out, TRACKING_DIR, f"{n}.txt"), overwrite)

    state: dict = {"key": None}

    def finish_sequence():
        st, key = state.get("tracker"), state["key"]
        if st is None:
            return
        if offline:
            # the sequence's scans again, named by their whole tracks: (item, npz path) with --out,
            # else (item, the Segments kept in memory)
            final = st.offline_classes()
            for item, kept in state["written"]:
                segs = read_segments(kept) if out is not None else kept
                ids = [final.get(int(t), (c, s)) for t, c, s in zip(segs.track_ids, segs.class_ids, segs.scores)]
                segs2 = rename(segs, [c for c, _ in ids], [s for _, s in ids])
                if out is not None:
                    write_classified(segs2, out, overwrite=True, min_score=min_score, misc=kitti_misc)
                if jsonl:
                    write_jsonl(segs2.records(), sys.stdout)
                if mcap is not None:
                    add_to_mcap(mcap, item, segs2, segs2.track_ids)
        if out is not None:
            rows = st.kitti_rows(state.get("calib"), offline=offline)
            write_tracking(os.path.join(out, TRACKING_DIR, f"{names[key]}.txt"), rows, overwrite=overwrite)
        state["tracker"] = None

    def write(item, segs):
        key = sequence_key(item)
        if key != state["key"]:
            finish_sequence()
            ds = item[0]
            state.update(key=key, tracker=SequenceTracker(), written=[], position=0, calib=None,
                         ego=EgoMotion(odometry, ds))
        ds, i = item
        pose = state["ego"](i, segs, lambda: load_scan(item).points)
        segs2 = state["tracker"].add(segs, pose, frame_number(item, state["position"]))
        state["position"] += 1
        if segs2.calib is not None:
            state["calib"] = segs2.calib
        if out is not None:
            npz = write_classified(segs2, out, overwrite=overwrite, min_score=min_score, misc=kitti_misc)[0]
            if offline:
                state["written"].append((item, npz))
        elif offline:   # no npz to read back: keep what the renaming and the records need
            state["written"].append((item, dataclasses.replace(segs2, labels=segs2.labels[:0], points=segs2.points[:0])))
        if not offline:
            if jsonl:
                write_jsonl(segs2.records(), sys.stdout)
            if mcap is not None:
                add_to_mcap(mcap, item, segs2, segs2.track_ids)
        return class_counts(segs2)

    batch = Batch(overwrite, False, keep_going, jobs, executor, ray_address)
    # online, each scan goes to the MCAP as it is written; offline, a sequence's scans go when it
    # ends, with their tracks' final classes (after an error or Ctrl-C it holds the sequences done)
    with detections_mcap(mcap_path, overwrite, min_score) as mcap:
        batch.run(items, item_name, scan_outputs(out), load_scan, RunTask(det), write)
        with DeferInterrupt():   # the last sequence's files, whole
            finish_sequence()
    batch.finish()
