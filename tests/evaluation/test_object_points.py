"""Which points are an object's: its instance's on a simulated scan, the points in its box elsewhere."""

import shutil

import numpy as np

from delis.evaluate.segmentation import object_point_sets
from delis.geometry import points_in_boxes
from delis.io.readers import open_input


def test_a_simulated_objects_points_are_the_points_its_rays_hit(tmp_path):
    from delis.simulate.writer import simulate

    simulate(tmp_path, 2, 3)
    for scan in open_input(str(tmp_path)):
        ids = scan.extra["gt_instance_ids"]
        assert len(ids) == len(scan.gt_boxes) > 0
        objs = object_point_sets(scan)
        inside = points_in_boxes(scan.points, scan.gt_boxes, 0.0)
        outside_share = []
        for (_, idx, _), i, m in zip(objs, ids, inside):
            assert np.array_equal(idx, np.flatnonzero(scan.instance == i))
            hit = m & (scan.instance > 0)   # the box's points of some object (not road, not stuff)
            if hit.sum() >= 20:             # are nearly all this one's
                assert np.isin(np.flatnonzero(hit), idx).mean() > 0.9
            if len(idx) >= 20:
                outside_share.append(1 - m[idx].mean())
        # the range noise puts some of an object's points just outside its (tight) box
        assert outside_share and max(outside_share) > 0.02


def test_labels_that_do_not_follow_the_simulators_rule_fall_back_to_the_boxes(tmp_path):
    from delis.simulate.writer import simulate

    simulate(tmp_path / "sim", 1, 3)
    label = next((tmp_path / "sim" / "labels").glob("*.label"))
    raw = np.fromfile(label, np.uint32)
    sem, inst = raw & 0xFFFF, raw >> 16
    shuffled = np.where(inst > 0, inst % 7 + 50, 0)   # instances that match no label_2 line
    (sem | (shuffled << 16)).astype(np.uint32).tofile(label)
    scan = open_input(str(tmp_path / "sim"))[0]
    assert "gt_instance_ids" not in scan.extra
    inside = points_in_boxes(scan.points, scan.gt_boxes, 0.0)
    assert all(np.array_equal(idx, np.flatnonzero(m)) for (_, idx, _), m in zip(object_point_sets(scan), inside))
    shutil.rmtree(tmp_path / "sim" / "labels")
    assert "gt_instance_ids" not in open_input(str(tmp_path / "sim"))[0].extra
