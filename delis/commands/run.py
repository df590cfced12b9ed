"""``delis run``: segment and classify in one pass."""

from __future__ import annotations

import sys

import click

from ._common import (Batch, batch_options, classifier_options, item_name, pipeline_config, scan_items, scan_outputs,
                      segment_options)


@click.command("run")
@click.argument("inputs", nargs=-1, required=True, metavar="INPUT...")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Directory for <frame>.npz (clusters + classes) and, where the scan has a calib, "
                   "<frame>.txt in the KITTI label format (score in column 16). Without it only the "
                   "JSON Lines are written.")
@click.option("--jsonl/--no-jsonl", default=True, show_default=True,
              help="One JSON object per cluster (with class and score) on stdout.")
@classifier_options
@segment_options
@batch_options
def command(inputs, out, model_path, jsonl, threads, complete_boxes, misc_bias, min_score, overwrite, skip_existing,
            keep_going, **opts):
    """Find and name the objects in scans: segment, then classify every cluster.

    INPUT is a .bin, a glob, a directory of scans, a KITTI object root (velodyne/ calib/
    label_2/), a KITTI raw drive or an odometry/SemanticKITTI sequence. The segment options
    are those of `delis segment`.

    \b
    Examples:
      delis run kitti/object/training --out preds/
      delis eval --gt kitti/object/training --pred preds/
      delis run scan.bin --no-jsonl --out preds/ --method hdbscan
    """
    from ..io.writers import cluster_records, write_jsonl
    from ..model.classify import Classifier, classify_segments, write_classified
    from ..pipeline import segment_scan

    if out is None and not jsonl:
        raise click.UsageError("nothing to write: give --out or leave --jsonl on")
    cfg = pipeline_config(**opts)
    clf = Classifier(model_path, threads=threads, misc_bias=misc_bias)
    items = scan_items(inputs)
    batch = Batch(overwrite, skip_existing, keep_going)

    outputs = scan_outputs(out)

    def work(item):
        ds, i = item
        segs = segment_scan(ds[i], cfg)
        classify_segments(segs, clf, complete=complete_boxes)
        if out:
            write_classified(segs, out, overwrite=overwrite, min_score=min_score)
        if jsonl:
            write_jsonl(cluster_records(segs), sys.stdout)

    batch.run(items, item_name, outputs, work, total=len(items))
    batch.finish()
