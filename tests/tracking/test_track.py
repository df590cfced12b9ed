"""Tracking: the tracking layout reader, the tracker on synthetic tracks, the KITTI tracking files
read back by TrackEval, and one `delis track` + `delis eval` on a few real frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import KITTI, RAW_DRIVE, delis, need

TRACKING = KITTI / "tracking" / "training"

CALIB = """P0: 7.215377e+02 0.0 6.095593e+02 0.0 0.0 7.215377e+02 1.728540e+02 0.0 0.0 0.0 1.0 0.0
P1: 7.215377e+02 0.0 6.095593e+02 -3.875744e+02 0.0 7.215377e+02 1.728540e+02 0.0 0.0 0.0 1.0 0.0
P2: 7.215377e+02 0.0 6.095593e+02 4.485728e+01 0.0 7.215377e+02 1.728540e+02 2.163791e-01 0.0 0.0 1.0 2.745884e-03
P3: 7.215377e+02 0.0 6.095593e+02 -3.395242e+02 0.0 7.215377e+02 1.728540e+02 2.199936e+00 0.0 0.0 1.0 2.729905e-03
R_rect 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_cam 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01
Tr_imu_velo 9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01
"""


def synthetic_root(tmp: Path, seqs=("0003",), frames=range(5, 8)) -> Path:
    """A tiny tracking root: each scan a road and one box of points, a label per frame."""
    root = tmp / "training"
    rng = np.random.default_rng(0)
    for s in seqs:
        (root / "velodyne" / s).mkdir(parents=True)
        (root / "calib").mkdir(exist_ok=True)
        (root / "label_02").mkdir(exist_ok=True)
        (root / "calib" / f"{s}.txt").write_text(CALIB)
        lines = []
        for f in frames:
            pts = np.c_[rng.uniform(-20, 20, (2000, 3)), rng.uniform(0, 1, 2000)].astype(np.float32)
            pts.tofile(root / "velodyne" / s / f"{f:06d}.bin")
            lines.append(f"{f} -1 DontCare -1 -1 -10 1 2 3 4 -1 -1 -1 -1000 -1000 -1000 -10")
            lines.append(f"{f} 7 Car 0 0 -1.5 500 150 600 250 1.5 1.6 3.9 1.0 1.7 {15 + f} 0.0")
        (root / "label_02" / f"{s}.txt").write_text("\n".join(lines) + "\n")
    return root


# --- the layout -----------------------------------------------------------------------------------

def test_tracking_layout_every_way_to_name_it(tmp_path):
    from delis.io.readers import open_input
    from delis.io.tracking import TrackingSequence

    root = synthetic_root(tmp_path, seqs=("0003", "0004"))
    whole = open_input(str(root))
    assert isinstance(whole, TrackingSequence) and whole.sequences == ["0003", "0004"]
    assert whole.frames[:3] == ["0003_000005", "0003_000006", "0003_000007"] and len(whole) == 6
    assert open_input(str(tmp_path)).sequences == ["0003", "0004"]                # the folder holding training/
    one = open_input(str(root / "velodyne" / "0004"))
    assert one.sequences == ["0004"] and one.frame_number(0) == 5
    assert open_input(f"{root}#0004").frames == one.frames
    scan = one[1]
    assert scan.extra["sequence"] == "0004" and list(scan.extra["gt_track_ids"]) == [7]
    assert scan.gt_types == ["Car"] and [o.type for o in scan.objects] == ["DontCare", "Car"]
    # camera z 21 m ahead -> about 21 m ahead of the Velodyne (its x), the box centre above the bottom
    assert abs(scan.gt_boxes[0, 0] - 21.3) < 0.3 and scan.calib.R0_rect.shape == (3, 3)
    from delis.errors import InputError

    with pytest.raises(InputError, match="no sequence '0009'"):
        open_input(f"{root}#0009")


def test_tracking_label_errors_name_the_file_and_line(tmp_path):
    from delis.errors import LabelError
    from delis.io.tracking import read_tracking_labels

    p = tmp_path / "0000.txt"
    p.write_text("0 1 Car 0 0 -1.5 500 150 600 250 1.5 1.6 3.9 1.0 1.7 15 0.0\n0 x Car 0 0\n")
    with pytest.raises(LabelError, match="line 2"):
        read_tracking_labels(p)


@pytest.mark.realdata
def test_real_tracking_sequence_reads_with_track_ids():
    need(TRACKING)
    from delis.io.readers import open_input

    ds = open_input(str(TRACKING / "velodyne" / "0006"))
    scan = ds[0]
    assert scan.frame == "0006_000000" and scan.points.shape[1] == 4 and scan.calib is not None
    ids = scan.extra["gt_track_ids"]
    assert len(ids) == len(scan.gt_types) and (ids >= 0).all()
    # the labelled cars hold points
    from delis.geometry import points_in_boxes

    cars = [k for k, t in enumerate(scan.gt_types) if t == "Car"]
    assert cars and points_in_boxes(scan.points, scan.gt_boxes[cars]).sum(1).min() > 10


# --- the tracker ----------------------------------------------------------------------------------

def test_tracker_keeps_ids_through_noise_and_gaps_and_obeys_birth_and_death():
    from delis.track import Tracker, TrackConfig

    rng = np.random.default_rng(1)
    cfg = TrackConfig()
    tr = Tracker(2, cfg)
    # three objects: a car at 10 m/s, a pedestrian at 1.4 m/s, a parked car; a fourth is born at scan 10;
    # the pedestrian is not seen in scans 15-16 (a gap within max_age) and the parked car goes at 20
    starts = {0: (0.0, 0.0, 10.0, 0.0), 1: (5.0, 8.0, 0.0, -1.4), 2: (20.0, -5.0, 0.0, 0.0), 3: (-10.0, 3.0, 5.0, 5.0)}
    seen_ids: dict[int, set] = {k: set() for k in starts}
    for t in range(30):
        truth, centres = [], []
        for k, (x, y, vx, vy) in starts.items():
            if (k == 3 and t < 10) or (k == 1 and t in (15, 16)) or (k == 2 and t >= 20):
                continue
            truth.append(k)
            centres.append([x + vx * 0.1 * t, y + vy * 0.1 * t] + rng.normal(0, 0.1, 2))
        order = rng.permutation(len(truth))        # the clusters come in any order
        truth = [truth[j] for j in order]
        probs = np.array([[0.9, 0.1] if k != 1 else [0.2, 0.8] for k in truth])
        res = tr.step(np.array(centres)[order], np.full(len(truth), 100), probs)
        for k, tid in zip(truth, res["track_ids"]):
            seen_ids[k].add(int(tid))
        if t == 25:
            assert len(tr) == 3                    # the parked car's track died after max_age misses
    assert all(len(v) == 1 for v in seen_ids.values()), seen_ids    # one id per object, kept
    assert len({next(iter(v)) for v in seen_ids.values()}) == 4     # and all different
    assert seen_ids[3] == {3}                                        # born as the fourth track
    final = tr.offline_classes()
    assert final[next(iter(seen_ids[1]))][0] == 1 and final[next(iter(seen_ids[0]))][0] == 0


def test_a_track_born_a_scan_ago_does_not_take_an_established_track_s_object():
    """Tracking 0000, scans 31-32 (held-out models): an 11-point fragment beside a parked car starts a
    track; next scan the car's cluster lies 0.48 m from that newborn track and 0.52 m from the car's
    own prediction. On the squared Mahalanobis distance alone the newborn track, its velocity unknown
    (8 m/s uncertain), was the nearer, took the car, and the car's track of 30 scans ended: an ID
    switch. The cost is now the negative log-likelihood, which weighs that uncertainty."""
    from delis.track import Tracker

    tr = Tracker(2)
    for t in range(10):   # a car seen for a second, coming nearer at 6 m/s (the sensor frame)
        res = tr.step(np.array([[20.0 - 0.6 * t, -1.0]]), np.array([500]), np.array([[0.9, 0.1]]))
    car = int(res["track_ids"][0])
    # scan 10: the car and a fragment 0.45 m from it start a second track
    res = tr.step(np.array([[14.0, -1.0], [13.8, -1.4]]), np.array([520, 11]), np.array([[0.9, 0.1], [0.2, 0.8]]))
    assert int(res["track_ids"][0]) == car and int(res["track_ids"][1]) != car
    fragment = int(res["track_ids"][1])
    # scan 11: only the car, between its prediction (13.4, -1.0) and the fragment's track (13.8, -1.4)
    res = tr.step(np.array([[13.55, -1.35]]), np.array([530]), np.array([[0.9, 0.1]]))
    assert int(res["track_ids"][0]) == car != fragment


def test_track_naming_outvotes_a_bad_view():
    from delis.track import Tracker

    tr = Tracker(2)
    for t in range(6):
        p = [[0.3, 0.7]] if t == 4 else [[0.9, 0.1]]            # one view says the other class
        res = tr.step(np.array([[10.0 + t, 0.0]]), np.array([200]), np.array(p))
        assert res["class_ids"][0] == 0 and res["track_ids"][0] == 0
    assert res["confirmed"][0]


def test_a_track_keeps_a_sure_name_online_while_its_views_allow_it():
    """Online, one sure view (>= keep_prob) names the track; far, sparse views that lean Misc keep
    it, a view that rules it out (the track passed on to a pole) does not, and Misc is never kept.
    ``delis eval`` recomputes the same namings from the recorded probabilities."""
    from delis.evaluate.tracking import track_namings
    from delis.track import Tracker

    P = np.array([[0.3, 0.1, 0.6],      # far: Misc
                  [0.8, 0.1, 0.1],      # near: surely a car (kept from here)
                  [0.2, 0.1, 0.7],      # far again: Misc, but keeps Car
                  [0.005, 0.0, 0.995],  # rules Car out: half and half (Misc)
                  [0.1, 0.1, 0.8]])     # plausible again: Car
    n = np.array([30, 300, 40, 40, 40])
    tr = Tracker(3, misc=2)
    got = [tr.step(np.array([[10.0 + 0.2 * t, 0.0], [-20.0, 5.0]]), np.array([n[t], 50]),
                   np.array([P[t], [0.0, 0.0, 1.0]])) for t in range(5)]
    assert [int(r["class_ids"][0]) for r in got] == [2, 0, 0, 2, 0]
    assert [int(r["class_ids"][1]) for r in got] == [2] * 5            # a sure Misc is not kept
    assert got[2]["scores"][0] == pytest.approx(0.8)                    # the kept name's sure views' mean
    frames = [{"class_names": ["Car", "Pedestrian", "Misc"], "track_ids": r["track_ids"],
               "n_points": np.array([n[t], 50]), "class_scores": np.array([P[t], [0.0, 0.0, 1.0]])}
              for t, r in enumerate(got)]
    track_namings(frames)
    assert [f["online"].tolist() for f in frames] == [r["class_ids"].tolist() for r in got]


def test_a_named_track_keeps_the_size_of_its_densest_view_of_that_class():
    """A car kept from a sure view must not take the fitted size of a denser view named Misc (a
    van's front seen closer, say): sizes are kept per class."""
    from delis.track import Tracker

    tr = Tracker(3, misc=2)
    steps = [([0.9, 0.0, 0.1], 60, [4.1, 1.7, 1.5], 0),     # a sure car view, the car's size
             ([0.3, 0.0, 0.7], 400, [2.7, 1.7, 1.8], -1),   # denser, named Misc: a fitted size of no class
             ([0.4, 0.0, 0.6], 80, [3.0, 1.6, 1.5], -1)]
    for t, (p, n, size, cls) in enumerate(steps):
        res = tr.step(np.array([[12.0 + 0.1 * t, 3.0]]), np.array([n]), np.array([p]), np.array([size]),
                      size_classes=np.array([cls]))
        assert int(res["class_ids"][0]) == 0                       # the kept name
        assert res["best_size"][0].tolist() == [4.1, 1.7, 1.5]     # and the car view's size, not the Misc view's


def test_tracks_confirm_after_min_hits_not_before():
    from delis.track import Tracker, TrackConfig

    tr = Tracker(1, TrackConfig(min_hits=3))
    out = [tr.step(np.array([[0.0, 0.0], [30.0 + 10 * t, 0.0]]), np.array([50, 50]), np.ones((2, 1)))
           for t in range(5)]
    # the first min_hits scans output everything (nothing could be confirmed yet); later a cluster
    # that jumps 10 m every scan is a new unconfirmed track each time, the still one is confirmed
    assert out[4]["confirmed"].tolist() == [True, False] and out[4]["track_ids"][0] == 0


# --- the KITTI tracking files, read by TrackEval ----------------------------------------------------

def test_written_tracking_file_is_read_by_trackeval(tmp_path):
    pytest.importorskip("trackeval")
    import contextlib
    import io

    import trackeval

    from delis.io.kitti import KittiObject
    from delis.io.tracking import read_tracking_results, write_tracking

    gt_rows, pred_rows = [], []
    for f in range(6):
        for tid, x in ((0, 100.0), (1, 700.0)):
            o = KittiObject("Car", 0.0, 0, -1.0, (x + 5 * f, 150.0, x + 5 * f + 120, 250.0), (1.5, 1.6, 3.9),
                            (1.0, 1.7, 20.0), 0.0)
            gt_rows.append((f, tid, o))
            from dataclasses import replace

            pred_rows.append((f, 10 + tid, replace(o, truncated=-1.0, occluded=-1, score=0.9)))
    gt = tmp_path / "gt"
    (gt / "label_02").mkdir(parents=True)
    write_tracking(gt / "label_02" / "0000.txt", gt_rows)
    (gt / "evaluate_tracking.seqmap.training").write_text("0000 empty 000000 000006\n")
    trk = tmp_path / "trackers" / "delis" / "data"
    write_tracking(trk / "0000.txt", pred_rows)
    back = read_tracking_results(trk / "0000.txt")
    assert sorted(back) == list(range(6)) and back[3][1][0] == 11 and back[3][1][1].score == 0.9
    cfg = {"GT_FOLDER": str(gt), "TRACKERS_FOLDER": str(tmp_path / "trackers"), "OUTPUT_FOLDER": str(tmp_path / "o"),
           "CLASSES_TO_EVAL": ["car"], "PRINT_CONFIG": False}
    ecfg = {"PRINT_RESULTS": False, "PRINT_CONFIG": False, "OUTPUT_SUMMARY": False, "OUTPUT_DETAILED": False,
            "PLOT_CURVES": False, "USE_PARALLEL": False, "DISPLAY_LESS_PROGRESS": True, "TIME_PROGRESS": False}
    with contextlib.redirect_stdout(io.StringIO()):
        res, _ = trackeval.Evaluator(ecfg).evaluate([trackeval.datasets.Kitti2DBox(cfg)],
                                                     [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR()])
    car = res["Kitti2DBox"]["delis"]["COMBINED_SEQ"]["car"]
    assert car["CLEAR"]["MOTA"] == pytest.approx(1.0) and car["CLEAR"]["IDSW"] == 0
    assert np.mean(car["HOTA"]["HOTA"]) == pytest.approx(1.0)


def test_a_track_of_a_labelled_car_at_the_image_s_edge_counts_and_one_outside_the_labels_does_not():
    """A car at the image's edge is labelled with its box centre outside the image. Its track used
    to be dropped with every prediction outside the camera's view, so the labelled car was a miss.
    A prediction that matches no counted object is still left out there (no labels to count it)."""
    from delis.evaluate.tracking import sequence_data
    from delis.simulate.writer import kitti_calib
    from delis.calib import in_camera_view

    calib = kitti_calib()
    edge = np.array([[9.0, 9.5, -0.9, 4.0, 1.7, 1.5, 0.0]])          # 46.5 deg off the axis: outside the image
    assert not in_camera_view(edge[:, :3], calib)[0]
    behind = np.array([-12.0, 0.0, -0.9, 4.0, 1.7, 1.5, 0.0])        # nothing labelled there
    frame = {"gt_types": ["Car"], "gt_boxes": edge, "gt_ids": np.array([7]), "gt_n_points": np.array([200]),
             "calib": calib, "objects_all": []}
    preds = {0: [(1, "Car", edge[0] + [0.3, 0, 0, 0, 0, 0, 0]), (2, "Car", behind)]}
    d = sequence_data([frame], preds, [0], "Car", "centre_2m")
    assert d["num_gt_dets"] == 1 and d["num_tracker_dets"] == 1      # the car's track in, the one behind out
    assert d["similarity_scores"][0][0, 0] > 0.9


def test_mot_metrics_count_a_switch_and_a_miss():
    pytest.importorskip("trackeval")
    from delis.evaluate.tracking import mot_metrics

    # one object over 4 frames; the tracker swaps its id at frame 2 and misses frame 3
    d = {"num_timesteps": 4, "num_gt_ids": 1, "num_tracker_ids": 2, "num_gt_dets": 4, "num_tracker_dets": 3,
         "gt_ids": [np.array([0])] * 4, "tracker_ids": [np.array([0]), np.array([0]), np.array([1]), np.zeros(0, int)],
         "similarity_scores": [np.ones((1, 1))] * 3 + [np.zeros((1, 0))]}
    m = mot_metrics([d])
    assert m["IDSW"] == 1 and m["FN"] == 1 and m["TP"] == 3 and m["MOTA"] == pytest.approx(50.0)


# --- end to end on real frames -----------------------------------------------------------------------

def small_tracking(tmp: Path, seq: str = "0006", n: int = 4) -> Path:
    """The real sequence's first ``n`` scans as links (nothing copied) with its calib and labels."""
    need(TRACKING / "velodyne" / seq)
    root = tmp / "training"
    (root / "velodyne" / seq).mkdir(parents=True)
    for f in sorted((TRACKING / "velodyne" / seq).glob("*.bin"))[:n]:
        (root / "velodyne" / seq / f.name).symlink_to(f)
    for sub in ("calib", "label_02"):
        (root / sub).mkdir()
        (root / sub / f"{seq}.txt").symlink_to(TRACKING / sub / f"{seq}.txt")
    return root


@pytest.mark.slow
@pytest.mark.realdata
def test_delis_track_and_eval_end_to_end(tmp_path):
    pytest.importorskip("trackeval")
    import json

    root = small_tracking(tmp_path)
    out = tmp_path / "out"
    rc, stdout, err = delis("track", root, "--out", out)
    assert rc == 0, err
    recs = [json.loads(l) for l in stdout.splitlines()]
    assert recs and all("track_id" in r and "class" in r for r in recs)
    by_frame = {}
    for r in recs:
        by_frame.setdefault(r["frame"], set()).add(r["track_id"])
    assert sorted(by_frame) == [f"0006_{i:06d}" for i in range(4)]
    assert len(by_frame["0006_000001"] & by_frame["0006_000000"]) > 10     # most clusters keep their track
    z = np.load(out / "0006_000002.npz")
    assert {"track_ids", "single_class_ids", "single_scores", "class_ids"} <= set(z.files)
    assert len(z["track_ids"]) == len(z["n_points"])
    # no oxts: the poses come from the clusters (the first scan's frame is the world; the car of
    # 0006 stands nearly still); --odometry none: no pose, the sensor frame
    assert np.allclose(np.load(out / "0006_000000.npz")["pose"], np.eye(4)) and np.abs(z["pose"][:2, 3]).max() < 1
    rc, _, err = delis("track", root, "--out", tmp_path / "none", "--no-jsonl", "--odometry", "none")
    assert rc == 0, err
    assert "pose" not in np.load(tmp_path / "none" / "0006_000002.npz").files
    lines = (out / "kitti_tracking" / "0006.txt").read_text().splitlines()
    assert lines and all(len(l.split()) == 18 for l in lines)
    assert {int(l.split()[0]) for l in lines} <= {0, 1, 2, 3}
    assert {l.split()[2] for l in lines} <= {"Car", "Pedestrian", "Cyclist"}
    # again: refused without --overwrite, nothing changed
    rc, _, err = delis("track", root, "--out", out, "--no-jsonl")
    assert rc != 0 and "exists" in err
    rc, stdout, err = delis("eval", "--gt", root, "--pred", out)
    assert rc == 0, err
    assert "named (track, online)" in stdout and "MOTA" in stdout and "| Car |" in stdout
    rc, stdout, err = delis("eval", "--gt", root, "--pred", out, "--json")
    rep = json.loads(stdout)["tracking"]["sequences"]["0006"]
    fn = rep["found_named"]
    assert fn["objects"] >= 4 and fn["found"] <= fn["objects"] and fn["online"] <= fn["found"]
    assert rep["mot"]["bev_iou"]["Car"]["gt_tracks"] >= 1


@pytest.mark.slow
@pytest.mark.realdata
def test_delis_track_offline_names_the_whole_track(tmp_path):
    root = small_tracking(tmp_path, n=3)
    out = tmp_path / "off"
    rc, stdout, err = delis("track", f"{root}#0006", "--out", out, "--offline")
    assert rc == 0, err
    import json

    recs = [json.loads(l) for l in stdout.splitlines()]
    cls = {}
    for r in recs:
        cls.setdefault(r["track_id"], set()).add(r["class"])
    assert all(len(v) == 1 for v in cls.values())          # offline: one class per track in every scan


def test_track_paths_hold_the_world_still_through_the_poses(tmp_path):
    from delis.track.history import track_paths

    files = []
    for t in range(3):
        pose = np.eye(4)
        pose[0, 3] = 2.0 * t                                  # the sensor drives 2 m a scan along x
        boxes = np.array([[10.0 - 2.0 * t, 1.0, 0, 4, 2, 1.5, 0]], np.float32)   # a parked car
        f = tmp_path / f"{t}.npz"
        np.savez(f, track_ids=np.array([5]), boxes=boxes, pose=pose)
        files.append(str(f))
    paths = track_paths(files)
    assert np.allclose(paths[files[2]][5], [[6.0, 1.0]] * 3)   # seen still, where it is now
    np.savez(tmp_path / "x.npz", boxes=np.zeros((0, 7)))
    assert track_paths([str(tmp_path / "x.npz")]) == {str(tmp_path / "x.npz"): {}}


@pytest.mark.slow
@pytest.mark.realdata
def test_delis_view_draws_the_tracks(tmp_path):
    pytest.importorskip("matplotlib")
    root = small_tracking(tmp_path, n=3)
    out = tmp_path / "out"
    rc, _, err = delis("track", root, "--out", out, "--no-jsonl")
    assert rc == 0, err
    rc, _, err = delis("view", out, "--out", tmp_path / "pics")
    assert rc == 0, err
    assert sorted(p.name for p in (tmp_path / "pics").iterdir()) == [f"0006_{i:06d}.png" for i in range(3)]


# --- ego motion from the clusters -----------------------------------------------------------------

def _landmark_scans(poses, rng):
    """Segments-like scans of 40 poles fixed in the world and 3 cars that drive, seen from ``poses``
    ((3, 3) world <- sensor in the plane), with 2 cm of noise on each centre."""
    from types import SimpleNamespace

    poles = rng.uniform([-30, -30], [60, 30], (40, 2))
    out = []
    for k, T in enumerate(poses):
        cars = np.array([[5.0 + 1.2 * k, 4.0], [20.0 - 0.8 * k, -3.5], [8.0 + 1.5 * k, -6.0]])
        world = np.vstack([poles, cars])
        inv = np.linalg.inv(T)
        local = world @ inv[:2, :2].T + inv[:2, 2] + rng.normal(0, 0.02, world.shape)
        n = len(local)
        boxes = np.zeros((n, 7))
        boxes[:, :2] = local
        boxes[:, 3:5] = [0.3, 0.3]
        boxes[-3:, 3:5] = [1.9, 1.7]     # the cars: small enough to count, and they move
        out.append(SimpleNamespace(centroids=np.column_stack([local, np.zeros(n)]), fitted_boxes=boxes, boxes=boxes,
                                   n_points=np.full(n, 30)))
    return out


def test_cluster_odometry_follows_a_turning_car_past_moving_ones():
    from delis.track.ego import ClusterOdometry, _se2

    rng = np.random.default_rng(3)
    poses, T = [], np.eye(3)
    for k in range(40):   # 10 m/s, turning 15 degrees a second from the 10th scan on
        poses.append(T)
        T = T @ _se2(np.radians(1.5) if k >= 10 else 0.0, (1.0, 0.0))
    odo = ClusterOdometry()
    est = [odo(s) for s in _landmark_scans(poses, rng)]
    for k in range(1, len(poses)):
        true = np.linalg.inv(poses[k - 1]) @ poses[k]
        e = est[k - 1][[0, 1, 3]][:, [0, 1, 3]]
        f = est[k][[0, 1, 3]][:, [0, 1, 3]]
        err = np.linalg.inv(true) @ np.linalg.inv(e) @ f
        assert np.hypot(err[0, 2], err[1, 2]) < 0.03 and abs(np.degrees(np.arctan2(err[1, 0], err[0, 0]))) < 0.2, k


def test_cluster_odometry_holds_the_prediction_without_landmarks():
    from types import SimpleNamespace

    from delis.track.ego import ClusterOdometry, _se2

    rng = np.random.default_rng(4)
    poses = [_se2(0.0, (1.0 * k, 0.0)) for k in range(3)]
    odo = ClusterOdometry()
    est = [odo(s) for s in _landmark_scans(poses, rng)]
    empty = SimpleNamespace(centroids=np.zeros((0, 3)), fitted_boxes=np.zeros((0, 7)), boxes=np.zeros((0, 7)),
                            n_points=np.zeros(0, int))
    nxt = odo(empty)     # no landmark: the last motion goes on
    np.testing.assert_allclose(nxt, est[-1] @ np.linalg.inv(est[-2]) @ est[-1], atol=1e-9)
    assert abs(nxt[0, 3] - 3.0) < 0.05


@pytest.mark.realdata
def test_cluster_odometry_agrees_with_the_oxts_of_a_raw_drive():
    """Raw drive 0001 (the car drives 1 m a scan): docs/results/odometry.md has the figures."""
    need(RAW_DRIVE)
    from delis.io.readers import open_input
    from delis.pipeline import PipelineConfig, segment_scan
    from delis.track.ego import ClusterOdometry, oxts_poses

    ds = open_input(str(RAW_DRIVE))
    pose = oxts_poses(ds)
    odo = ClusterOdometry()
    n = min(len(ds), 30)
    est = [odo(segment_scan(ds[i], PipelineConfig())) for i in range(n)]
    truth = [pose(i) for i in range(n)]
    errs = []
    for k in range(1, n):
        d_true = np.linalg.inv(truth[k - 1]) @ truth[k]
        d_est = np.linalg.inv(est[k - 1]) @ est[k]
        errs.append(np.hypot(*(d_true[:2, 3] - d_est[:2, 3])))
    assert np.mean(errs) < 0.10, np.mean(errs)
