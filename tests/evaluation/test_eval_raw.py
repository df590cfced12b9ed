"""delis eval on KITTI raw drives: tracklets as KITTI objects, so detection AP works as on object roots."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import CALIB_TEXT, delis, small_drive
from delis.io.kitti import format_label, objects_to_velo_boxes, read_calib


def test_tracklet_poses_become_kitti_objects_with_their_occlusion_and_truncation(tmp_path):
    from delis.io.raw import TrackletPose, tracklets_to_objects

    (tmp_path / "c.txt").write_text(CALIB_TEXT)
    calib = read_calib(tmp_path / "c.txt")
    box = np.array([15.0, 1.0, -0.9, 4.0, 1.8, 1.5, 0.3])
    left_edge = np.array([6.0, 5.5, -0.9, 4.0, 1.8, 1.5, 0.0])   # half out of the image on the left
    poses = [TrackletPose("Car", box, 0, 0), TrackletPose("Person (sitting)", box, 2, 0),
             TrackletPose("Car", box, -1, 0), TrackletPose("Car", left_edge, 1, 1),
             TrackletPose("Car", box, 0, 2)]
    objs = tracklets_to_objects(poses, calib)
    assert [o.type for o in objs] == ["Car", "Person_sitting", "Car", "Car", "Car"]
    assert [o.occluded for o in objs] == [0, 2, 3, 1, 0]
    assert objs[0].truncated == 0.0 and objs[4].truncated == 1.0
    assert 0.1 < objs[3].truncated < 0.9 and objs[3].bbox[0] == 0.0     # measured share outside the image
    # the camera-frame boxes come back to the tracklet boxes
    back = objects_to_velo_boxes(objs[:1], calib)[0]
    assert np.allclose(back[:6], box[:6], atol=1e-6) and abs(back[6] - box[6]) < 1e-3
    x1, y1, x2, y2 = objs[0].bbox
    assert 0 < x1 < x2 < 1242 and 0 < y1 < y2 < 375 and y2 - y1 > 25


@pytest.mark.slow
@pytest.mark.realdata
def test_eval_on_a_raw_drive_scores_its_own_tracklets_perfectly(tmp_path):
    """The issue: `delis eval --gt <raw drive>` stopped at 'no ground-truth label'."""
    from delis.io.raw import RawDrive

    drive = small_drive(tmp_path, 108)   # the devkit's AP needs 40 objects or more to reach 100
    ds = RawDrive(str(drive))
    pred = tmp_path / "pred"
    pred.mkdir()
    n_obj = 0
    for i, frame in enumerate(ds.frames):
        objs = [replace(o, score=1.0 - 1e-3 * (n_obj + k)) for k, o in enumerate(ds.label_objects(i))]
        n_obj += len(objs)
        (pred / f"{frame}.txt").write_text(format_label(objs))
    assert 400 < n_obj <= 572          # SOURCES.md: 572 boxes, less those behind the image
    code, out, err = delis("eval", "--gt", drive, "--pred", pred, "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["frames"] == 108
    car = rep["ap"]["Car"]
    for m in ("2d", "aos", "bev", "3d"):
        assert car[m]["R40"]["moderate"] == pytest.approx(100.0, abs=1e-3), (m, car[m])   # AOS: rotation_y rounded to 0.01 in the .txt
    # difficulty comes from the tracklets' occlusion and truncation and the 2D height
    counts = rep["n_gt"]["Car"]
    assert 0 < counts["easy"] <= counts["moderate"] <= counts["hard"]


@pytest.mark.slow
@pytest.mark.realdata
def test_run_then_eval_on_a_raw_drive(tmp_path):
    drive = small_drive(tmp_path, 4)
    code, _, err = delis("run", drive, "--out", tmp_path / "pred", "--no-jsonl", "--jobs", "2")
    assert code == 0, err
    code, out, err = delis("eval", "--gt", drive, "--pred", tmp_path / "pred")
    assert code == 0, err
    assert "Detection: 4 frames" in out and "Segmentation: 4 frames" in out
    # a frame of another drive is refused, naming it
    (tmp_path / "pred" / "000001.txt").write_text("")
    code, _, err = delis("eval", "--gt", drive, "--pred", tmp_path / "pred")
    assert code == 2 and "000001" in err and "not a scan of the raw drive" in err
