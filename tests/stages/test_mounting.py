"""The mounting height found from the scan (issue 24, item 2): a sensor mounted higher gives the
same objects, with a warning; a scan in another unit says so."""

import subprocess
import sys
import warnings
from collections import Counter

import numpy as np
import pytest

import delis
from delis.config import OptionError
from delis.ground import GroundConfig, mount_offset, mounting
from delis.io.base import Scan
from delis.io.segments import read_segments
from delis.pipeline import MountingWarning, UnitsWarning, segment_scan

from conftest import OBJECT_ROOT, need, synthetic_scan, write_object_root

SHIFT = 1.23   # a sensor 1.23 m higher than KITTI's: the road at about -2.96 m


def shifted(points, dz=-SHIFT):
    q = np.array(points, np.float32)
    q[:, 2] += dz
    return q


def run(fn, *args, **kw):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = fn(*args, **kw)
    return out, [x.category for x in w]


def named(segs) -> Counter:
    c = Counter(np.asarray(segs.class_names)[segs.class_ids].tolist())
    return Counter({k: c[k] for k in ("Car", "Pedestrian", "Cyclist")})


def test_mounting_finds_the_road_of_the_synthetic_scan_and_of_it_shifted():
    p = synthetic_scan()
    assert mounting(p).height == pytest.approx(1.73, abs=0.03)
    assert mounting(shifted(p)).height == pytest.approx(1.73 + SHIFT, abs=0.03)
    m = mounting(p[:10])   # too few points near the sensor: no height
    assert np.isnan(m.height)


def test_mount_offset_brings_the_found_road_to_the_profile_height_or_to_the_given_one():
    auto = GroundConfig()
    assert mount_offset(auto, 1.73 + 0.29) == pytest.approx(0.29) and mount_offset(auto, 1.73 - 0.29) == pytest.approx(-0.29)
    assert mount_offset(auto, 2.96) == pytest.approx(SHIFT)
    assert mount_offset(auto, float("nan")) == 0.0 and mount_offset(auto, None) == 0.0
    assert mount_offset(GroundConfig(sensor_height=1.73), 2.96) == 0.0
    assert mount_offset(GroundConfig(sensor_height=2.0), 1.73) == pytest.approx(0.27)


def test_the_synthetic_scan_shifted_gives_the_same_clusters_shifted_and_a_warning():
    p = synthetic_scan()
    a, wa = run(segment_scan, Scan("0", "a.bin", p))
    b, wb = run(segment_scan, Scan("0", "b.bin", shifted(p)))
    assert MountingWarning not in wa and MountingWarning in wb and UnitsWarning not in wa + wb
    # each brought to its own road: the same shift but for the found heights' difference
    assert abs(float(a.z_offset)) < 0.03 and float(b.z_offset) - float(a.z_offset) == pytest.approx(SHIFT, abs=1e-3)
    assert np.array_equal(a.labels, b.labels)
    # in the scan's own frame: shifted by exactly the offset
    assert np.allclose(b.centroids, a.centroids - [0, 0, SHIFT], atol=1e-4)
    assert np.allclose(b.boxes[:, 2], a.boxes[:, 2] - SHIFT, atol=1e-4)
    assert np.allclose(b.context, a.context, atol=0.05)
    det = delis.Detector()
    assert det.classify(a).class_ids.tolist() == det.classify(b).class_ids.tolist()


def test_the_z_offset_travels_in_the_npz(tmp_path):
    b, _ = run(segment_scan, Scan("000001", "b.bin", shifted(synthetic_scan())))
    b.save(tmp_path, formats="npz")
    back = read_segments(tmp_path / "000001.npz")
    assert float(back.z_offset) == pytest.approx(float(b.z_offset))


def test_a_scan_in_millimetres_or_squeezed_into_a_metre_asks_for_metres():
    p = synthetic_scan()
    for q in (p * np.float32(1000), p * np.float32(0.01)):
        q[:, 3] = p[:, 3]
        with pytest.warns(UnitsWarning, match=r"metres \(not"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", delis.pipeline.NonFiniteWarning)
                segment_scan(Scan("0", "mm.bin", q))
    _, w = run(segment_scan, Scan("0", "m.bin", p))
    assert UnitsWarning not in w


def test_the_sensor_height_option_takes_auto_or_a_positive_number():
    assert delis.Detector().config.ground.sensor_height == "auto"
    assert delis.Detector(sensor_height="2.96").config.ground.sensor_height == 2.96
    assert delis.Detector(sensor_height=2.96).config.ground.sensor_height == 2.96
    for bad in (-1.0, 0, "high"):
        with pytest.raises(OptionError, match="sensor_height"):
            delis.Detector(sensor_height=bad)


@pytest.mark.realdata
@pytest.mark.slow
def test_kitti_frames_shifted_up_give_the_same_named_objects():
    root = need(OBJECT_ROOT)
    det = delis.Detector()
    frames = sorted((root / "velodyne").glob("*.bin"))[:5]
    before, after = Counter(), Counter()
    for f in frames:
        p = np.fromfile(f, np.float32).reshape(-1, 4)
        a, wa = run(det.detect, p, frame=f.stem)
        b, wb = run(det.detect, shifted(p), frame=f.stem)
        assert wa == [] and wb == [MountingWarning], (f.stem, wa, wb)
        na, nb = named(a), named(b)
        # within one object per scan, counted class by class
        assert sum(abs(na[k] - nb[k]) for k in ("Car", "Pedestrian", "Cyclist")) <= 1, (f.stem, na, nb)
        before += na
        after += nb
    for k in ("Car", "Pedestrian", "Cyclist"):
        assert abs(before[k] - after[k]) <= len(frames), (before, after)


@pytest.mark.realdata
def test_a_kitti_frame_with_its_sensor_height_given_gives_the_clusters_shifted():
    p = np.fromfile(need(OBJECT_ROOT) / "velodyne" / "000002.bin", np.float32).reshape(-1, 4)
    a = segment_scan(Scan("0", "a", p), delis.Detector(sensor_height=1.73).config)
    b, w = run(segment_scan, Scan("0", "b", shifted(p)), delis.Detector(sensor_height=1.73 + SHIFT).config)
    assert w == [] and float(b.z_offset) == pytest.approx(SHIFT)
    # the same clusters but for float rounding at a few thresholds: nearly every centroid has its
    # twin exactly SHIFT lower
    d = np.linalg.norm(a.centroids[:, None] - SHIFT * np.array([0, 0, 1]) - b.centroids[None], axis=2).min(1)
    assert abs(len(a) - len(b)) <= 2 and (d < 1e-3).mean() >= 0.95


@pytest.mark.slow
def test_the_command_line_says_it_once_per_batch(tmp_path):
    scans = {f"00000{i}": shifted(synthetic_scan(i)) for i in range(3)}
    root = write_object_root(tmp_path / "root", scans)
    r = subprocess.run([sys.executable, "-m", "delis", "segment", str(root), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.startswith("delis: warning:")]
    assert len(lines) == 2, r.stderr
    assert "the road lies 2.96 m below the sensor, not the 1.73 m the defaults assume (mounting height?)" in lines[0]
    assert "and 2 more scans" in lines[1]
