"""delis view: the pictures are made, and hold what they should where they should."""

import subprocess
import sys

import numpy as np
import pytest

from delis.api import Detector
from delis.io.kitti import format_label, read_calib, velo_box_to_object
from delis.io.readers import open_input
from delis.io.segments import read_segments
from delis.io.writers import write_classified

from conftest import CALIB_TEXT, delis, synthetic_scan, write_object_root

pytest.importorskip("matplotlib")


def _hex(h):
    return np.array([int(h[i:i + 2], 16) for i in (1, 3, 5)]) / 255.0


def _near(img, xy_pix, colour, radius=6, tol=0.12):
    """How many pixels within ``radius`` of (col, row) are within ``tol`` of ``colour`` (RGB 0-1)."""
    c, r = np.round(xy_pix).astype(int)
    win = img[max(r - radius, 0):r + radius + 1, max(c - radius, 0):c + radius + 1, :3]
    return int((np.abs(win - colour).max(-1) < tol).sum())


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """A synthetic object root (three objects; labels for two of them, one with a class it is not
    called, plus one where nothing is), and `delis run` output for it."""
    tmp = tmp_path_factory.mktemp("view")
    pts = synthetic_scan()
    calib = None
    root = write_object_root(tmp / "root", {"000001": pts}, CALIB_TEXT)
    calib = read_calib(root / "calib" / "000001.txt")
    det = Detector(shape_model=False)  # the network alone: the boxes this picture test was laid out on
    segs = det.detect(open_input(str(root))[0])
    # ground truth: the box of the car-sized cluster at (8, 3), the person at (12, -4), and a car at
    # (25, 10) where the scan has no points: found, found, missed
    boxes = np.asarray(segs.fitted_boxes, np.float64)
    near = lambda x, y: int(np.argmin(np.hypot(boxes[:, 0] - x, boxes[:, 1] - y)))
    a, b = near(8, 3), near(12, -4)
    # the picture is what is tested, not the model: name the uniform boxes of points as a person
    # would (the bundled model may call such synthetic blocks Misc, which is drawn faint)
    names = list(segs.class_names)
    segs.class_ids = np.full(len(segs), names.index("Car"), np.int32)
    segs.class_ids[b] = names.index("Pedestrian")
    segs.scores = np.full(len(segs), 0.9, np.float32)
    pred_b = str(segs.class_names[segs.class_ids[b]])
    objs = [velo_box_to_object(boxes[a], calib, "Tram" if str(segs.class_names[segs.class_ids[a]]) != "Misc" else "Car"),
            velo_box_to_object(boxes[b], calib, pred_b),  # the class it is called: found
            velo_box_to_object(np.array([25.0, 10, -1.0, 4.0, 1.8, 1.5, 0.3]), calib, "Car")]
    (root / "label_2").mkdir()
    (root / "label_2" / "000001.txt").write_text(format_label(objs))
    write_classified(segs, str(tmp / "preds"))
    return tmp, root, segs


@pytest.mark.slow
def test_bird_eye_picture_draws_clusters_boxes_rings_and_ground_truth(labelled, tmp_path):
    import matplotlib.image as mpimg

    from delis.view import CLASS_COLOURS, STATUS_COLOURS, frame_view, render_bev_mapped

    tmp, root, segs = labelled
    code, _, err = delis("view", tmp / "preds" / "000001.npz", "--out", tmp_path / "a.png", "--gt", root)
    assert code == 0, err
    img = mpimg.imread(tmp_path / "a.png")
    # the picture the command wrote is the one render_bev makes for the same frame: use its pixel map
    gt_scan = open_input(str(root))[0]
    view = frame_view(read_segments(tmp / "preds" / "000001.npz"), gt_scan.points, gt_scan)
    assert view.gt_status == ["wrong class", "found", "missed"] and view.scan_points
    png, to_pixel = render_bev_mapped(view)
    assert img.shape[:2] == mpimg.imread(__import__("io").BytesIO(png)).shape[:2]
    classes = view.classes
    for k, b in enumerate(view.boxes):
        col = _hex(CLASS_COLOURS.get(classes[k], "#2ca02c"))
        # the cluster's points and box are drawn in its class colour, where the cluster is
        assert _near(img, to_pixel(b[None, :2])[0], col) > 5, (k, classes[k])
        # and its heading tick runs from the centre to the front edge
        front = b[:2] + b[3] / 2 * np.array([np.cos(b[6]), np.sin(b[6])])
        assert _near(img, to_pixel(front[None])[0], col, radius=3) > 0
    # the missed object is outlined where it is, in the "missed" colour, and nothing else is there
    b = view.gt_boxes[2]
    c, s_ = np.cos(b[6]), np.sin(b[6])
    corners = [b[:2] + [u * c - v * s_, u * s_ + v * c] for u in (-b[3] / 2, b[3] / 2) for v in (-b[4] / 2, b[4] / 2)]
    drawn = 1 - 0.55 * (1 - _hex(STATUS_COLOURS["missed"]))  # the outline's colour at its alpha, on white
    assert all(_near(img, to_pixel(np.array([q]))[0], drawn, radius=4, tol=0.08) > 3 for q in corners)
    assert _near(img, to_pixel(b[None, :2])[0], np.ones(3), radius=4, tol=0.25) > 60  # inside: nothing drawn
    # found objects carry the "found" colour, others found as another class theirs (drawn under the cluster's box)
    assert _near(img, to_pixel(view.gt_boxes[1:2, :2])[0], _hex(STATUS_COLOURS["found"]), radius=12, tol=0.35) > 0
    assert _near(img, to_pixel(view.gt_boxes[:1, :2])[0], _hex(STATUS_COLOURS["wrong class"]), radius=25, tol=0.35) > 0
    # range rings: the 30 m ring crosses straight ahead at x = 30, y = 0, in grey; empty space is white
    assert _near(img, to_pixel(np.array([[30.0, 0.0]]))[0], np.array([0.75, 0.75, 0.75]), radius=3, tol=0.2) > 0
    assert _near(img, to_pixel(np.array([[45.0, -25.0]]))[0], np.ones(3), radius=4, tol=0.02) == 81


@pytest.mark.slow
def test_view_of_an_unlabelled_scan_writes_png_ply_and_refuses_to_overwrite(labelled, tmp_path):
    tmp, root, segs = labelled
    scan = tmp_path / "scan.npy"
    np.save(scan, synthetic_scan())
    write_classified(Detector().detect(open_input(str(scan))[0]), str(tmp_path / "p"))  # what `delis run` writes
    code, _, err = delis("view", tmp_path / "p", "--out", tmp_path / "v", "--ply", tmp_path / "ply")
    assert code == 0, err
    png = (tmp_path / "v" / "scan.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, err = delis("view", tmp_path / "p", "--out", tmp_path / "v")
    assert code == 3 and "output exists" in err and (tmp_path / "v" / "scan.png").read_bytes() == png
    # the PLY: every scan point, coloured by its cluster's class, with cluster and score per point
    from delis.io.ply import read_ply
    from delis.view import CLASS_COLOURS

    pts = read_ply(tmp_path / "ply" / "scan.ply")
    assert np.array_equal(pts[:, :3], synthetic_scan()[:, :3])
    plyfile = pytest.importorskip("plyfile")
    v = plyfile.PlyData.read(str(tmp_path / "ply" / "scan.ply"))["vertex"]
    segs = read_segments(tmp_path / "p" / "scan.npz")
    k = np.asarray(v["cluster"])
    assert np.array_equal(k, segs.labels)
    for c in range(len(segs)):
        name = str(segs.class_names[segs.class_ids[c]])
        want = (_hex(CLASS_COLOURS[name]) * 255).round()
        got = np.column_stack([v["red"], v["green"], v["blue"]])[k == c]
        assert (got == want).all() and np.allclose(v["score"][k == c], segs.scores[c])
    # a scan that cannot be found any more: the clusters' own points, with a warning
    scan.unlink()
    code, _, err = delis("view", tmp_path / "p" / "scan.npz", "--out", tmp_path / "gone.png")
    assert code == 0 and "cannot be read" in err and (tmp_path / "gone.png").exists()
    code, _, err = delis("view", tmp_path / "p" / "scan.npz", tmp_path / "p" / "scan.npz", "--out", tmp_path / "x.png")
    assert code == 2 and "give a directory" in err


def test_rerun_recording_steps_through_the_frames(labelled, tmp_path):
    pytest.importorskip("rerun")
    import rerun.chunk as ch

    tmp, root, segs = labelled
    preds = tmp_path / "preds"
    preds.mkdir()
    for frame in ("000001", "000002"):
        s = read_segments(tmp / "preds" / "000001.npz")
        s.frame = frame
        write_classified(s, str(preds))
    code, _, err = delis("view", preds, "--rerun", tmp_path / "d.rrd", "--gt", root)
    assert code == 0, err
    rows = {}
    for c in ch.RrdReader(str(tmp_path / "d.rrd")).stream():
        if not c.is_static:
            assert "frame" in c.timeline_names
            rows[str(c.entity_path)] = rows.get(str(c.entity_path), 0) + c.num_rows
    # both frames' points and boxes; ground truth only where --gt has the frame
    assert rows == {"/scan/points": 2, "/scan/clusters": 2, "/scan/ground_truth": 1}
    assert delis("view", preds, "--rerun", tmp_path / "d.rrd")[0] == 3


def test_boxes_headings_and_labels_are_drawn_where_the_boxes_are():
    import io

    import matplotlib.image as mpimg

    from delis.view import CLASS_COLOURS, FrameView, render_bev_mapped

    b = np.array([20.0, -10.0, -1.0, 4.5, 2.0, 1.5, 0.6])
    pts = np.array([[5.0, 5.0, -1.0]])  # one point, far from the box: nothing else draws there
    view = FrameView("f", pts, np.array([-1]), b[None], ["Car"], np.array([0.9]))
    png, to_pixel = render_bev_mapped(view)
    img = mpimg.imread(io.BytesIO(png))
    car = _hex(CLASS_COLOURS["Car"])
    c, s = np.cos(b[6]), np.sin(b[6])
    for u in (-b[3] / 2, b[3] / 2):
        for v in (-b[4] / 2, b[4] / 2):
            assert _near(img, to_pixel(np.array([b[:2] + [u * c - v * s, u * s + v * c]]))[0], car, radius=3) > 0
    mid_back = b[:2] - b[3] / 4 * np.array([c, s])   # on no edge and not on the heading tick
    mid_front = b[:2] + b[3] / 4 * np.array([c, s])  # on the heading tick
    assert _near(img, to_pixel(mid_back[None])[0], car, radius=2) == 0
    assert _near(img, to_pixel(mid_front[None])[0], car, radius=2) > 0
    # "Car 0.90" is written to the left of the box (on the page), in its colour
    left = to_pixel(np.array([[b[0], b[1] + 3.5]]))[0]
    assert _near(img, left - [12, 0], car, radius=12, tol=0.3) > 5


def test_a_missing_optional_package_is_named_with_its_extra(labelled, tmp_path):
    tmp, root, segs = labelled
    code = ("import sys; sys.modules['matplotlib'] = None; sys.modules['rerun'] = None; from delis.cli import main; "
            "main(sys.argv[1:])")
    for args, extra in ((["--out", tmp_path / "a.png"], "plots"), (["--rerun", tmp_path / "a.rrd"], "rerun")):
        p = subprocess.run([sys.executable, "-c", code, "view", tmp / "preds" / "000001.npz", *map(str, args)],
                           capture_output=True, text=True)
        assert p.returncode == 2 and f"pip install 'delis[{extra}]'" in p.stderr and "Traceback" not in p.stderr
