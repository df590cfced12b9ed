"""Readers and bad input: each fault gets a clear error naming the file, and a non-zero exit."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from delis.cli import cli
from delis.errors import CalibError, InputError, LabelError
from delis.io.kitti import read_calib, read_label, read_velodyne, velo_box_to_object
from delis.io.raw import read_tracklets
from delis.io.readers import open_input

from conftest import CALIB_TEXT, delis, synthetic_scan, write_object_root


def test_bin_size_not_a_multiple_of_16(tmp_path):
    f = tmp_path / "bad.bin"
    f.write_bytes(b"\0" * 20)
    with pytest.raises(InputError, match="not a multiple of 16") as e:
        read_velodyne(f)
    assert str(f) in str(e.value)
    code, out, err = delis("segment", f, "--out", tmp_path / "o")
    assert code != 0 and "bad.bin" in err and "multiple of 16" in err and "Traceback" not in err
    assert not (tmp_path / "o" / "bad.npz").exists()


def test_empty_scan(tmp_path):
    f = tmp_path / "empty.bin"
    f.write_bytes(b"")
    code, _, err = delis("segment", f)
    assert code != 0 and "empty.bin" in err and "empty scan" in err


@pytest.mark.slow
def test_non_finite_points_are_dropped_with_a_warning(tmp_path):
    pts = synthetic_scan()
    pts[:10, 0] = np.nan
    pts[10:12, 2] = np.inf
    f = tmp_path / "nan.bin"
    pts.tofile(f)
    code, out, err = delis("segment", f, "--out", tmp_path / "o", "--no-jsonl")
    assert code == 0
    assert "dropped 12 points with NaN or inf" in err and "nan.bin" in err
    z = np.load(tmp_path / "o" / "nan.npz")
    assert z["labels"].shape == (len(pts),) and (z["labels"][:12] == -1).all()
    allbad = np.full((5, 4), np.nan, dtype=np.float32)
    allbad.tofile(tmp_path / "allnan.bin")
    code, _, err = delis("segment", tmp_path / "allnan.bin")
    assert code != 0 and "every point has a NaN or inf" in err


def test_missing_calib_where_a_stage_needs_one(tmp_path):
    f = tmp_path / "a.bin"
    synthetic_scan().tofile(f)
    code, _, err = delis("segment", f, "--camera-fov")
    assert code != 0 and "a.bin" in err and "needs a calib" in err
    # a label file with no calib beside it cannot be brought into the Velodyne frame
    root = write_object_root(tmp_path / "root", {"000001": synthetic_scan()},
                             labels={"000001": "Car 0 0 0 0 0 10 10 1.5 1.6 3.9 1 1.6 10 0\n"})
    with pytest.raises(CalibError, match="calib is needed"):
        open_input(str(root))[0]


def test_malformed_label_line(tmp_path):
    root = write_object_root(tmp_path / "root", {"000001": synthetic_scan()}, CALIB_TEXT,
                             labels={"000001": "Car 0 0 0 0 0 10 10 1.5 1.6 3.9 1 1.6 10 0\nCar 0 0 oops\n"})
    with pytest.raises(LabelError, match="line 2: expected 15 or 16 fields") as e:
        read_label(root / "label_2" / "000001.txt")
    assert "000001.txt" in str(e.value)
    # inference does not read labels (issue 11, defect 3); where they are used, the line is named
    code, _, err = delis("train", root, "--out", tmp_path / "m.pt", "--epochs", "1")
    assert code != 0 and "000001.txt: line 2" in err


def test_malformed_calib(tmp_path):
    f = tmp_path / "c.txt"
    f.write_text("P2: 1 2 3\n")
    with pytest.raises(CalibError, match="P2 has 3 values"):
        read_calib(f)


def test_directory_with_no_scans(tmp_path):
    (tmp_path / "nothing").mkdir()
    (tmp_path / "nothing" / "readme.txt").write_text("hi")
    code, _, err = delis("segment", tmp_path / "nothing")
    assert code != 0 and "nothing" in err and "no scans" in err
    code, _, err = delis("segment", tmp_path / "missing_dir")
    assert code != 0 and "no such file" in err


@pytest.mark.slow
def test_existing_output_is_refused_skipped_or_replaced(tmp_path):
    f = tmp_path / "000001.bin"
    synthetic_scan().tofile(f)
    out = tmp_path / "o"
    assert delis("segment", f, "--out", out, "--no-jsonl")[0] == 0
    target = out / "000001.npz"
    target.write_bytes(b"user's precious file")
    code, _, err = delis("segment", f, "--out", out, "--no-jsonl")
    assert code != 0 and "output exists" in err and "--overwrite" in err
    assert target.read_bytes() == b"user's precious file"
    code, _, err = delis("segment", f, "--out", out, "--no-jsonl", "--skip-existing")
    assert code == 0 and target.read_bytes() == b"user's precious file"
    code, _, _ = delis("segment", f, "--out", out, "--no-jsonl", "--overwrite")
    assert code == 0 and "labels" in np.load(target).files
    assert not [p for p in os.listdir(out) if p.endswith(".part")]   # no temp files left


def test_keep_going_finishes_the_batch_and_exits_non_zero(tmp_path):
    d = tmp_path / "scans"
    d.mkdir()
    synthetic_scan(0).tofile(d / "000001.bin")
    (d / "000002.bin").write_bytes(b"\0" * 17)
    synthetic_scan(1).tofile(d / "000003.bin")
    code, _, err = delis("segment", d, "--out", tmp_path / "stop", "--no-jsonl")
    assert code != 0 and not (tmp_path / "stop" / "000003.npz").exists()
    code, out, err = delis("segment", d, "--out", tmp_path / "go", "--keep-going")
    assert code == 1
    assert "000002.bin" in err and "1 failed" in err
    assert sorted(os.listdir(tmp_path / "go")) == ["000001.npz", "000003.npz"]
    frames = {json.loads(line)["frame"] for line in out.splitlines()}
    assert frames == {"000001", "000003"}


def test_segment_output_contract(tmp_path):
    f = tmp_path / "000007.bin"
    pts = synthetic_scan()
    pts.tofile(f)
    code, out, err = delis("segment", f, "--out", tmp_path / "o")
    assert code == 0, err
    recs = [json.loads(line) for line in out.splitlines()]
    assert len(recs) == 3                                       # the three boxes
    for r in recs:
        assert set(r) >= {"frame", "cluster", "n_points", "centroid", "box"}
        assert set(r["box"]) == {"center", "size", "yaw"} and len(r["box"]["size"]) == 3
    z = np.load(tmp_path / "o" / "000007.npz")
    assert z["labels"].dtype == np.int32 and z["labels"].shape == (len(pts),)
    assert z["points"].shape == (3, 128, 3) and z["centroids"].shape == (3, 3) and z["n_points"].shape == (3,)
    assert (z["labels"][:20000] == -1).mean() > 0.99            # the road is ground
    sizes = sorted(np.round(np.array([r["box"]["size"][0] for r in recs]), 0))
    assert sizes == [1.0, 4.0, 4.0] or sizes == [1.0, 4.0, 5.0]


@pytest.mark.realdata
def test_reads_every_real_input_kind(object_root, sequence, tmp_path):
    ds = open_input(str(object_root))
    # as many scans as velodyne/ holds, however many frames shared/ has by now
    n_bins = len(list((object_root / "velodyne").glob("*.bin")))
    assert n_bins >= 1 and len(ds) == n_bins and ds.kind == "KITTI object root"
    assert ds.frames == sorted(p.stem for p in (object_root / "velodyne").glob("*.bin"))
    s = ds[ds.frames.index("000000")]   # one Pedestrian at ~8 m
    assert s.points.dtype == np.float32 and s.points.shape[1] == 4 and s.calib is not None
    assert s.gt_types == ["Pedestrian"] and s.gt_boxes.shape == (1, 7)
    # the label box round-trips through the camera frame
    o = velo_box_to_object(s.gt_boxes[0], s.calib, "Pedestrian")
    assert np.allclose(o.location, s.objects[0].location, atol=1e-6)
    assert abs(o.rotation_y - s.objects[0].rotation_y) < 1e-3   # heading is projected onto the BEV plane
    assert abs(o.bbox[3] - s.objects[0].bbox[3]) < 5                      # 2D box bottom, pixels
    one = open_input(str(object_root / "velodyne" / "000076.bin"))[0]     # a lone .bin finds its labels
    assert one.gt_boxes.shape[0] == 9
    seq = open_input(str(sequence))[0]
    assert seq.semantic.shape == (len(seq.points),) and seq.instance.max() > 0
    assert seq.gt_types.count("Car") >= 10
    globbed = open_input(str(object_root / "velodyne" / "00000*.bin"))
    assert len(globbed) == len(list((object_root / "velodyne").glob("00000*.bin")))
    assert len(globbed) < len(ds)


def test_raw_drive_through_pykitti_with_tracklets(tmp_path):
    pytest.importorskip("pykitti")
    date = tmp_path / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    (drive / "oxts" / "data").mkdir(parents=True)
    for i in range(2):
        synthetic_scan(i).tofile(drive / "velodyne_points" / "data" / f"{i:010d}.bin")
        (drive / "oxts" / "data" / f"{i:010d}.txt").write_text(" ".join(["0"] * 30) + "\n")
    (drive / "oxts" / "timestamps.txt").write_text("2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.064389445\n")
    (date / "calib_imu_to_velo.txt").write_text("R: 1 0 0 0 1 0 0 0 1\nT: -0.8 0.3 -0.8\n")
    (date / "calib_velo_to_cam.txt").write_text(
        "R: 7.5e-03 -9.99e-01 -6.2e-04 1.48e-02 7.28e-04 -9.99e-01 9.99e-01 7.5e-03 1.48e-02\nT: -4.0e-03 -7.6e-02 -2.7e-01\n")
    P = "7.2e+02 0 6.1e+02 0 0 7.2e+02 1.7e+02 0 0 0 1 0"
    R = "1 0 0 0 1 0 0 0 1"
    (date / "calib_cam_to_cam.txt").write_text("".join(f"R_rect_0{k}: {R}\nP_rect_0{k}: {P}\n" for k in range(4)))
    (drive / "tracklet_labels.xml").write_text("""<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>
<boost_serialization signature="serialization::archive" version="9">
<tracklets class_id="0" tracking_level="0" version="0"><count>1</count><item_version>1</item_version>
<item class_id="1" tracking_level="0" version="1"><objectType>Car</objectType>
<h>1.5</h><w>1.8</w><l>4.0</l><first_frame>1</first_frame>
<poses class_id="2" tracking_level="0" version="0"><count>1</count><item_version>2</item_version>
<item class_id="3" tracking_level="0" version="2"><tx>8.0</tx><ty>3.0</ty><tz>-1.68</tz><rx>0</rx><ry>0</ry>
<rz>0.1</rz><state>1</state><occlusion>0</occlusion><occlusion_kf>0</occlusion_kf><truncation>0</truncation>
<amt_occlusion>0</amt_occlusion><amt_occlusion_kf>0</amt_occlusion_kf><amt_border_l>0</amt_border_l>
<amt_border_r>0</amt_border_r><amt_border_kf>0</amt_border_kf></item></poses><finished>1</finished></item>
</tracklets></boost_serialization>""")
    t = read_tracklets(str(drive / "tracklet_labels.xml"))
    assert list(t) == [1] and t[1][0][0] == "Car"
    assert np.allclose(t[1][0][1], [8.0, 3.0, -1.68 + 0.75, 4.0, 1.8, 1.5, 0.1])
    ds = open_input(str(drive))
    assert ds.kind == "raw drive" and len(ds) == 2
    s0, s1 = ds[0], ds[1]
    assert s0.gt_boxes.shape == (0, 7) and s1.gt_types == ["Car"] and s1.calib is not None
    code, out, err = delis("segment", drive, "--out", tmp_path / "o")
    assert code == 0, err
    assert sorted(os.listdir(tmp_path / "o")) == ["2011_09_26_drive_0001_sync_0000000000.npz",
                                                 "2011_09_26_drive_0001_sync_0000000001.npz"]


def test_help_lists_the_defaults():
    res = CliRunner().invoke(cli, ["segment", "--help"])
    assert res.exit_code == 0
    assert "--radius FLOAT" in res.output and "default: 0.35" in res.output


def test_a_scan_on_standard_input(tmp_path):
    pts = synthetic_scan()
    p = subprocess.run([sys.executable, "-m", "delis", "segment", "-", "--out", str(tmp_path / "o")],
                       input=pts.tobytes(), capture_output=True)
    assert p.returncode == 0, p.stderr
    assert len(p.stdout.decode().splitlines()) == 3
    assert np.load(tmp_path / "o" / "stdin.npz")["labels"].shape == (len(pts),)
    p = subprocess.run([sys.executable, "-m", "delis", "segment", "-"], input=b"\0" * 20, capture_output=True)
    assert p.returncode != 0 and b"<stdin>: size 20 bytes is not a multiple of 16" in p.stderr


def _feed(fifo, data: bytes) -> None:
    """Write ``data`` into the named pipe ``fifo`` from another thread (its reader blocks until then)."""
    import threading

    def write():
        with open(fifo, "wb") as f:
            f.write(data)

    threading.Thread(target=write, daemon=True).start()


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="named pipes are POSIX")
def test_a_named_pipe_is_read_as_it_comes(tmp_path):
    """``delis run <(zcat scan.bin.gz)`` hands delis /dev/fd/N, a pipe: it used to fail as "cannot
    write: Not a directory" (the pipe taken for a folder), and a pipe inside velodyne/ as an empty
    scan (its size is 0 before it is read)."""
    pts = synthetic_scan()
    f = tmp_path / "scan.bin"
    f.write_bytes(pts.tobytes())
    fifo = tmp_path / "pipe.bin"
    os.mkfifo(fifo)
    _feed(fifo, pts.tobytes())
    ds = open_input(str(fifo))
    assert ds.frames == ["pipe"] and np.array_equal(ds[0].points, pts)
    _feed(fifo, pts.tobytes())
    np.testing.assert_array_equal(read_velodyne(fifo), pts)
    # the command, as a shell's process substitution gives it: the same clusters as the file
    code, _, err = delis("segment", f, "--no-jsonl", "--out", tmp_path / "file")
    assert code == 0, err
    _feed(fifo, pts.tobytes())
    code, _, err = delis("segment", fifo, "--no-jsonl", "--frame", "scan", "--out", tmp_path / "pipe")
    assert code == 0, err
    a, b = np.load(tmp_path / "file" / "scan.npz"), np.load(tmp_path / "pipe" / "scan.npz")
    for k in ("labels", "centroids", "boxes", "raw_points"):
        np.testing.assert_array_equal(a[k], b[k])
    assert open_input(str(tmp_path)).frames == ["pipe", "scan"]   # a pipe in a folder of scans is one of them
    _feed(fifo, b"\0" * 20)
    code, _, err = delis("segment", fifo)
    assert code != 0 and f"{fifo}: size 20 bytes is not a multiple of 16" in err and "Traceback" not in err


def test_an_input_that_cannot_be_read_is_named_as_an_input(tmp_path, monkeypatch):
    """An OSError while an input is opened (here a folder's listing refused) is the input's fault,
    with its name; the CLI's catch-all had called it 'cannot write'."""
    import delis.io.files as F

    def refused(path):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(F.os, "listdir", refused)
    with pytest.raises(InputError, match="cannot read: Permission denied") as e:
        open_input(str(tmp_path))
    assert str(tmp_path) in str(e.value)
