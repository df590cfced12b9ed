"""delis simulate: ray casting, labels, determinism and the written KITTI folder."""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace

import numpy as np
import pytest

from delis.geometry import box_corners, points_in_boxes
from delis.io.kitti import objects_to_velo_boxes, read_calib, read_label, read_velodyne
from delis.simulate.config import SensorConfig
from delis.simulate.ground import Ground
from delis.simulate.raycast import cast
from delis.simulate.scene import Scene, SimObject
from delis.simulate.shapes import box_prim
from delis.simulate.writer import kitti_calib, make_labels, simulate

EXACT = SensorConfig(n_columns=1000, range_noise=0.0, drop_random=0.0, weak_return_threshold=1e-12,
                     glass_return=1.0, reflectance_noise=0.0, ego_vehicle=False)
FLAT = Ground(v_left=30.0, v_right=-30.0, kerb=0.0)


def _box_object(x, y, l, w, h, yaw, type_="Car", ground=FLAT):
    z0 = ground.height_at(x, y)
    prims = [box_prim(x, y, z0, z0 + h, l, w, yaw, 10, 0.5)]
    return SimObject(prims, type_, np.array([x, y, z0 + h / 2, l, w, h, yaw]))


def test_box_points_lie_on_its_faces():
    box = _box_object(10.0, 2.0, 4.0, 1.8, 1.5, 0.3)
    scene = Scene(FLAT, [box])
    res = cast(scene, EXACT, np.random.default_rng(0))
    pts = res.points[res.obj == 0, :3].astype(np.float64)
    assert len(pts) > 100
    x, y, zc, l, w, h, yaw = box.box
    d = pts - [x, y, zc]
    c, s = math.cos(yaw), math.sin(yaw)
    u, v = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    rel = np.stack([np.abs(u) / (l / 2), np.abs(v) / (w / 2), np.abs(d[:, 2]) / (h / 2)], axis=1)
    tol = 1e-4  # float32 output
    assert (rel <= 1 + tol).all(), "a point lies outside the box"
    assert np.allclose(rel.max(axis=1), 1.0, atol=tol), "a point lies inside the box, not on a face"
    # only faces that look at the sensor: the near end, the near side and the top (below the sensor)
    faces = rel.argmax(axis=1)
    assert set(np.unique(faces)) <= {0, 1, 2}
    su, sv = -(c * x + s * y), -(-s * x + c * y)  # the sensor in the box frame
    assert (np.sign(u[faces == 0]) == np.sign(su)).all() and (np.sign(v[faces == 1]) == np.sign(sv)).all()
    assert (d[faces == 2, 2] > 0).all() and (faces == 2).any() and (faces == 0).any()
    # everything else returned is ground, at the ground height
    g = res.points[res.obj == -1]
    assert np.allclose(g[:, 2], -1.73, atol=1e-3)


def test_occluded_object_is_labelled_occluded():
    front = _box_object(8.0, 0.0, 4.0, 1.8, 1.5, 0.0)
    back = _box_object(16.0, 1.0, 5.0, 2.0, 2.2, 0.0, "Van")
    scene = Scene(FLAT, [front, back])
    res = cast(scene, EXACT, np.random.default_rng(0))
    assert res.n_alone[1] > 0 and res.n_first[1] < res.n_alone[1]
    labels = make_labels(scene, res, kitti_calib())
    by_obj = dict(zip(labels.object_index, labels.objects))
    assert by_obj[0].occluded == 0
    assert by_obj[1].occluded >= 2
    # and alone, the back car is fully visible
    res1 = cast(Scene(FLAT, [back]), EXACT, np.random.default_rng(0))
    assert make_labels(Scene(FLAT, [back]), res1, kitti_calib()).objects[0].occluded == 0


def test_2d_box_is_projection_of_3d_box():
    calib = kitti_calib()
    car = _box_object(12.0, -1.0, 4.2, 1.7, 1.45, 0.4)
    scene = Scene(FLAT, [car])
    res = cast(scene, EXACT, np.random.default_rng(0))
    obj = make_labels(scene, res, calib).objects[0]
    assert obj.type == "Car" and obj.truncated == 0.0
    uv, depth = calib.cam_to_image(calib.velo_to_cam(box_corners(car.box)[0]))
    assert (depth > 0).all()
    assert np.allclose(obj.bbox, [*uv.min(0), *uv.max(0)], atol=1e-6)
    # location is the bottom centre in the camera frame; the box goes back to the same Velodyne box
    # (to within the h/2 * tilt that objects_to_velo_boxes's camera-vertical convention gives)
    back = objects_to_velo_boxes([obj], calib)[0]
    assert np.allclose(back[:6], car.box[:6], atol=0.02)
    assert abs(math.remainder(back[6] - car.box[6], 2 * math.pi)) < 1e-3


def test_truncated_and_out_of_view_objects():
    calib = kitti_calib()
    beside = _box_object(3.5, 5.0, 4.0, 1.8, 1.5, 0.0)   # half out of the left image edge
    behind = _box_object(-12.0, 0.0, 4.0, 1.8, 1.5, 0.0)  # behind the camera: not labelled
    scene = Scene(FLAT, [beside, behind])
    res = cast(scene, EXACT, np.random.default_rng(0))
    labels = make_labels(scene, res, calib)
    assert labels.object_index == [0]
    assert 0.2 < labels.objects[0].truncated < 1.0
    assert res.n_points[1] > 0 and (labels.instance[res.obj == 1] == 0).all()


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


SMALL = SensorConfig(n_columns=600)


@pytest.mark.slow
def test_same_seed_same_bytes(tmp_path):
    simulate(tmp_path / "a", 2, seed=7, sensor=SMALL)
    simulate(tmp_path / "b", 2, seed=7, sensor=SMALL)
    simulate(tmp_path / "c", 2, seed=8, sensor=SMALL)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_refuses_to_overwrite(tmp_path):
    from delis.errors import OutputExistsError

    simulate(tmp_path, 1, seed=1, sensor=SMALL)
    with pytest.raises(OutputExistsError):
        simulate(tmp_path, 1, seed=1, sensor=SMALL)
    simulate(tmp_path, 1, seed=1, sensor=SMALL, overwrite=True)


def test_written_folder_reads_back(tmp_path):
    simulate(tmp_path, 1, seed=3, sensor=replace(SensorConfig(), n_columns=1000))
    pts = read_velodyne(tmp_path / "velodyne" / "000000.bin")
    calib = read_calib(tmp_path / "calib" / "000000.txt")
    objs = read_label(tmp_path / "label_2" / "000000.txt")
    lab = np.fromfile(tmp_path / "labels" / "000000.label", dtype=np.uint32)
    assert len(lab) == len(pts) and np.isfinite(pts).all()
    assert (pts[:, 3] >= 0).all() and (pts[:, 3] <= 1).all()
    assert np.allclose(calib.P2, kitti_calib().P2)
    sem, inst = lab & 0xFFFF, lab >> 16
    assert set(np.unique(sem)) <= {10, 11, 20, 30, 31, 40, 48, 49, 50, 51, 70, 71, 72, 80, 81}
    real = [o for o in objs if o.type != "DontCare"]
    assert real and all(o.type in {"Car", "Van", "Truck", "Pedestrian", "Cyclist", "Misc"} for o in real)
    assert [o.type for o in objs[len(real):]] == ["DontCare"] * (len(objs) - len(real))  # DontCare last
    assert inst.max() <= len(real)
    boxes = objects_to_velo_boxes(real, calib)
    inside = points_in_boxes(pts, boxes, margin=0.1)  # 2 cm range noise, labels rounded to 1 cm
    for k in range(1, len(real) + 1):
        mine = inst == k
        if mine.any():  # every point of instance k lies in label line k's box
            assert inside[k - 1, mine].all()
    # ground-class points near the car lie at the ground under it (1.73 m below the sensor)
    near = (np.hypot(pts[:, 0], pts[:, 1]) < 6) & np.isin(sem, [40, 48, 49, 72])
    assert near.sum() > 1000 and np.all(np.abs(pts[near, 2] + 1.73) < 0.4)


def test_full_scan_point_count():
    from delis.simulate.writer import simulate_frame

    counts = [len(simulate_frame(i, seed=0).result.points) for i in range(2)]
    assert all(110_000 <= c <= 130_000 for c in counts), counts


def test_glass_passes_rays_to_what_lies_behind():
    """Rays through a vehicle's window that the pane does not return go on to the wall behind;
    rays through a building's window return from the room behind the pane."""
    pane = box_prim(10.0, 0.0, -1.73, -0.73, 0.2, 4.0, 0.0, 10, 0.5, glass=True)  # a car's window, 10 m ahead
    wall = box_prim(20.0, 0.0, -1.73, 2.0, 0.5, 12.0, 0.0, 50, 0.5)
    scene = Scene(FLAT, [SimObject([pane]), SimObject([wall])])
    glass = replace(EXACT, glass_return=0.25)
    rays_on_pane = cast(Scene(FLAT, [SimObject([pane])]), EXACT, np.random.default_rng(0)).n_first[0]
    through = cast(scene, glass, np.random.default_rng(0))
    blocked = cast(scene, replace(glass, glass_through=False), np.random.default_rng(0))
    assert rays_on_pane > 100
    # the pane keeps about a quarter; without glass_through the rest is lost, with it the wall gets them
    assert 0.15 < through.n_points[0] / rays_on_pane < 0.35
    assert through.n_points[0] == blocked.n_points[0]
    extra = np.setdiff1d(through.ray, blocked.ray)  # rays that now return: from behind the pane
    assert len(extra) > 0.6 * rays_on_pane and len(np.setdiff1d(blocked.ray, through.ray)) == 0
    assert (through.points[np.isin(through.ray, extra), 0] > 9.9).all()  # behind the pane's front face
    assert through.n_points[1] > blocked.n_points[1]  # the wall among them
    assert through.n_first[1] == blocked.n_first[1]  # occlusion still counts the pane's object first
    # a building window: the room behind returns, a few metres beyond the pane
    window = box_prim(10.0, 0.0, -1.73, 0.5, 0.06, 4.0, 0.0, 50, 0.4, glass=True)
    res = cast(Scene(FLAT, [SimObject([window])]), glass, np.random.default_rng(0))
    x = res.points[res.obj == 0, 0]
    room = x > 10.2
    lo, hi = glass.window_interior_depth
    g, w = glass.glass_return, glass.window_interior_return
    assert abs(room.mean() - (1 - g) * w / (g + (1 - g) * w)) < 0.05
    assert x[room].max() < 10.0 + hi + 0.1


def test_cli_simulate(tmp_path):
    from click.testing import CliRunner

    from delis.cli import cli

    r = CliRunner().invoke(cli, ["simulate", "--out", str(tmp_path), "--scenes", "1", "--seed", "2",
                                 "--columns", "400"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "velodyne" / "000000.bin").exists()
    assert '"frame": "000000"' in r.output


def test_labelled_boxes_never_overlap_and_cyclists_ride_beside_the_parked_row():
    from delis.evaluate.iou import nearest_gaps
    from delis.simulate.config import SceneConfig
    from delis.simulate.scene import generate_scene

    cfg = SceneConfig()
    road_cyclists = 0
    for seed in range(40):
        scene = generate_scene(np.random.default_rng(seed), cfg)
        objs = [o for o in scene.objects if o.type is not None]
        boxes = np.array([[o.box[0], o.box[1], o.box[3], o.box[4], o.box[6]] for o in objs])
        gaps = nearest_gaps(boxes)
        assert (gaps > 0).all(), f"scene {seed}: labelled boxes overlap"
        g = scene.ground
        parked_edges = {min((g.v_left, g.v_right), key=lambda e: abs(e - g.to_road(o.box[0], o.box[1])[1]))
                        for o in objs if o.name == "parked"}
        for o in objs:
            v = g.to_road(o.box[0], o.box[1])[1]
            if o.name == "cyclist" and g.v_right < v < g.v_left:   # in the road, not in a parked row
                road_cyclists += 1
                assert all(abs(e - v) >= cfg.parked_row_width for e in parked_edges), f"scene {seed}"
    assert road_cyclists > 10
