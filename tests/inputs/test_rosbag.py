"""ROS bags in (delis/io/rosbag.py) and detections to an MCAP for Foxglove out (delis/io/mcap_out.py).

The bags are written at test time: an MCAP by kitti2mcap from the real raw drive 0001, and ROS 1,
ROS 2 (sqlite3) and ROS 2 (MCAP storage) bags by rosbags' own writers, from the same scans or from
synthetic ones. Nothing is mocked: the readers read real files, the pipeline segments real scans.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import delis, read_mcap, small_drive, synthetic_scan

rosbags = pytest.importorskip("rosbags", reason="the ROS bag reader needs rosbags: pip install 'delis[ros]'")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from delis import Detector  # noqa: E402
from delis.errors import InputError, OutputExistsError  # noqa: E402
from delis.io.readers import open_input  # noqa: E402
from delis.io.rosbag import RosBag  # noqa: E402

N_SCANS = 3
STORE = get_typestore(Stores.ROS2_HUMBLE)
STORE1 = get_typestore(Stores.ROS1_NOETIC)   # ROS 1 bags: the ROS 1 definitions (a Header with seq)
PC2 = "sensor_msgs/msg/PointCloud2"
T0 = 1_317_042_145_951_199_337


def _umask() -> int:
    import os

    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def cloud_msg(points, stamp_ns, *, fields=None, dtype=None, height=1, row_pad=0, bigendian=False, frame="velodyne",
              store=STORE):
    """A sensor_msgs/PointCloud2 of ``points`` (N, 4): by default x y z intensity float32 packed; or
    ``dtype`` (a numpy structured dtype whose names are the field names), organised in ``height``
    rows with ``row_pad`` padding bytes after each."""
    T = store.types
    pts = np.asarray(points)
    if dtype is None:
        dtype = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": ["<f4"] * 4})
    dtype = dtype.newbyteorder(">") if bigendian else dtype
    rec = np.zeros(len(pts), dtype=dtype)
    for j, n in enumerate(dtype.names[:4]):
        rec[n] = pts[:, j]
    width = len(pts) // height
    step = dtype.itemsize
    rows = rec.view(np.uint8).reshape(height, width * step)
    data = np.concatenate([rows, np.zeros((height, row_pad), np.uint8)], axis=1).reshape(-1)
    codes = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}
    if fields is None:
        fields = [T["sensor_msgs/msg/PointField"](name=n, offset=dtype.fields[n][1],
                                                  datatype=codes[dtype.fields[n][0].str[1:]], count=1)
                  for n in dtype.names]
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    time = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    extra = {"seq": 7} if store is STORE1 else {}
    header = T["std_msgs/msg/Header"](stamp=time, frame_id=frame, **extra)
    return T[PC2](header=header, height=height, width=width, fields=fields, is_bigendian=bigendian,
                  point_step=step, row_step=width * step + row_pad, data=data, is_dense=False)


def write_bag(path: Path, kind: str, topics: dict) -> Path:
    """Write ``topics`` {topic: [(log time ns, message, msgtype), ...]} as a ``kind`` bag: "ros1"
    (``path``.bag; the messages are made again with the ROS 1 definitions), "sqlite3" or "mcap" (a
    ROS 2 bag folder ``path``)."""
    if kind == "ros1":
        path = path.with_suffix(".bag")
        with Writer1(path) as w:
            for topic, msgs in topics.items():
                c = w.add_connection(topic, msgs[0][2], typestore=STORE1)
                for t, m, typ in msgs:
                    w.write(c, t, STORE1.serialize_ros1(_as_ros1(m), typ))
        return path
    plugin = StoragePlugin.SQLITE3 if kind == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        for topic, msgs in topics.items():
            c = w.add_connection(topic, msgs[0][2], typestore=STORE)
            for t, m, typ in msgs:
                w.write(c, t, STORE.serialize_cdr(m, typ))
    return path


def _as_ros1(msg):
    """The same message with the ROS 1 types (std_msgs/Header has a seq there)."""
    from dataclasses import fields, is_dataclass

    if isinstance(msg, list):
        return [_as_ros1(m) for m in msg]
    if not is_dataclass(msg):
        return msg
    cls = STORE1.types[msg.__msgtype__]
    kw = {f.name: _as_ros1(getattr(msg, f.name)) for f in fields(msg)
          if f.name in cls.__dataclass_fields__ and not f.name.startswith("__")}
    if msg.__msgtype__ == "std_msgs/msg/Header":
        kw["seq"] = 7
    return cls(**kw)


def drive_scans(tmp_path):
    from delis.io.raw import RawDrive

    drive = small_drive(tmp_path / "kitti", N_SCANS)
    ds = RawDrive(str(drive))
    stamps = [ts for ts in _velo_stamps(drive)[:N_SCANS]]
    return drive, ds, stamps


def _velo_stamps(drive: Path) -> list[int]:
    """The drive's Velodyne timestamps (ns since the epoch, as kitti2mcap reads them)."""
    from datetime import datetime, timezone

    out = []
    for line in (drive / "velodyne_points" / "timestamps.txt").read_text().split("\n"):
        if line.strip():
            d, _, frac = line.strip().partition(".")
            sec = int(datetime.strptime(d, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc).timestamp())
            out.append(sec * 1_000_000_000 + int(frac.ljust(9, "0")[:9]))
    return out


def assert_same_clusters(a, b):
    assert len(a) == len(b) > 0
    det = Detector()
    for sa, sb in zip(a, b):
        assert np.array_equal(sa.points, sb.points)
        ga, gb = det.segment(sa), det.segment(sb)
        assert len(ga) > 10
        for k in ("labels", "n_points", "centroids", "boxes", "raw_points"):
            assert np.array_equal(getattr(ga, k), getattr(gb, k)), k


@pytest.mark.slow
@pytest.mark.realdata
def test_an_mcap_made_by_kitti2mcap_from_drive_0001_gives_the_drive_s_clusters(tmp_path):
    k2m = pytest.importorskip("kitti2mcap.cli", reason="kitti2mcap is not installed (pip install kitti2mcap)")
    drive, raw, stamps = drive_scans(tmp_path)
    out = tmp_path / "drive.mcap"
    date = drive.parent.name
    assert k2m.main(["--date", date, "--drive", drive.name.split("_")[-2], "--kitti-dir", str(drive.parent.parent),
                     "--output", str(out), "--frames", str(N_SCANS), "--cameras", "", "--no-imu"]) == 0
    bag = open_input(str(out))
    assert isinstance(bag, RosBag) and len(bag) == N_SCANS and bag.topic == "/kitti/velodyne_points"
    assert bag.sensor_frame == "velodyne"
    # frame ids: the header stamps, seconds_nanoseconds, zero-padded, in time order
    assert bag.frames == sorted(bag.frames)
    for f, ns in zip(bag.frames, stamps):
        sec, nsec = (int(x) for x in f.split("_"))
        assert len(f) == 20 and abs(sec * 1_000_000_000 + nsec - ns) <= 1   # kitti2mcap rounds through a float
    assert_same_clusters([raw[i] for i in range(N_SCANS)], [bag[i] for i in range(N_SCANS)])
    # out of order, and again: the same scans
    assert np.array_equal(bag[2].points, raw[2].points) and np.array_equal(bag[0].points, raw[0].points)

    # the CLI: segment the MCAP and the drive, the same npz arrays under the stamp frame ids
    code, _, err = delis("segment", out, "--no-jsonl", "--out", tmp_path / "m", "--jobs", "2")
    assert code == 0, err
    code, _, err = delis("segment", drive, "--no-jsonl", "--out", tmp_path / "d")
    assert code == 0, err
    for i, f in enumerate(bag.frames):
        a, b = np.load(tmp_path / "m" / f"{f}.npz"), np.load(tmp_path / "d" / f"{raw.frames[i]}.npz")
        for k in ("labels", "centroids", "boxes", "n_points", "points"):
            assert np.array_equal(a[k], b[k]), (f, k)


@pytest.mark.realdata
@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bags_written_by_rosbags_read_back_the_drive_s_points_and_clusters(tmp_path, kind):
    _, raw, stamps = drive_scans(tmp_path)
    scans = [raw[i] for i in range(N_SCANS)]
    msgs = [(t, cloud_msg(s.points, t), PC2) for s, t in zip(scans, stamps)]
    bag = open_input(str(write_bag(tmp_path / "bag", kind, {"/velodyne_points": msgs})))
    assert isinstance(bag, RosBag) and bag.ros2 == (kind != "ros1")
    assert bag.frames == [f"{t // 10**9:010d}_{t % 10**9:09d}" for t in stamps]
    assert_same_clusters(scans, list(bag))


@pytest.mark.parametrize("kind", ["ros1", "sqlite3"])
def test_pointcloud2_layouts_types_offsets_endianness_padding_and_rings(tmp_path, kind):
    pts = synthetic_scan(3)[:6000].astype(np.float64)
    src = np.c_[pts[:, :3], np.round(pts[:, 3] * 200)]
    want = src.astype(np.float32)
    # x y z as float64 out of order and unaligned, intensity as uint8, a field not read, padding at the end
    dt = np.dtype({"names": ["x", "y", "z", "intensity", "ring"], "formats": ["<f8", "<f8", "<f8", "u1", "<u2"],
                   "offsets": [12, 20, 4, 3, 0], "itemsize": 32})
    msgs = [(T0, cloud_msg(src, T0, dtype=dt), PC2),                                     # unorganised, little-endian
            (T0 + 1, cloud_msg(src, T0 + 1, dtype=dt, bigendian=True), PC2),             # big-endian
            (T0 + 2, cloud_msg(src, T0 + 2, height=60, row_pad=12), PC2),                # organised, padded rows
            (T0 + 3, cloud_msg(src, 0), PC2)]                                             # stamp unset: log time
    bag = RosBag(write_bag(tmp_path / "layouts", kind, {"/os_cloud_node/points": msgs}))
    a, b, c, d = list(bag)
    assert np.array_equal(bag[1].points, b.points) and np.array_equal(bag[-1].points, d.points)   # sought by time
    for s in (a, b, d):
        assert np.array_equal(s.points, want) and "ring" not in s.extra
    assert np.array_equal(c.points, want)
    assert np.array_equal(c.extra["ring"], np.repeat(np.arange(60), 100))
    assert bag.frames[3] == f"{(T0 + 3) // 10**9:010d}_{(T0 + 3) % 10**9:09d}"
    # a cloud without intensity reads 0 there
    T = STORE.types
    xyz = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3})
    bag2 = RosBag(write_bag(tmp_path / "xyz", kind, {"/p": [(T0, cloud_msg(src, T0, dtype=xyz), PC2)]}))
    assert np.array_equal(bag2[0].points[:, :3], want[:, :3]) and not bag2[0].points[:, 3].any()
    # a field that lies outside point_step is a clear error naming the message
    bad = cloud_msg(src, T0, fields=[T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=7, count=1)
                                     for n, o in (("x", 0), ("y", 4), ("z", 14))])
    bag3 = RosBag(write_bag(tmp_path / "bad", kind, {"/p": [(T0, bad, PC2)]}))
    with pytest.raises(InputError, match=r"bad.*:/p@.*field 'z' \(offset 14, 4 bytes\) does not fit in point_step 16"):
        bag3[0]


@pytest.mark.slow
def test_two_pointcloud2_topics_need_topic(tmp_path):
    a, b = synthetic_scan(0), synthetic_scan(1)
    path = write_bag(tmp_path / "two", "mcap", {"/front/points": [(T0, cloud_msg(a, T0), PC2)],
                                                 "/rear/points": [(T0 + 5, cloud_msg(b, T0 + 5), PC2),
                                                                  (T0 + 5, cloud_msg(b, T0 + 5), PC2)]})
    with pytest.raises(InputError, match=r"2 sensor_msgs/msg/PointCloud2 topics \(/front/points, /rear/points\): "
                                         r"pick one with --topic"):
        open_input(str(path))
    front, rear = open_input(str(path), topic="/front/points"), open_input(str(path), topic="/rear/points")
    assert np.array_equal(front[0].points, a) and len(front) == 1
    # two messages with one stamp: two frames, the second named _2
    assert rear.frames == [rear.frames[0], rear.frames[0] + "_2"] and np.array_equal(rear[1].points, b)
    with pytest.raises(InputError, match="topic /nope is not in the bag"):
        open_input(str(path), topic="/nope")
    code, out, err = delis("segment", path, "--no-jsonl", "--out", tmp_path / "o")
    assert code == 2 and "pick one with --topic" in err and "Traceback" not in err
    code, out, err = delis("segment", path, "--topic", "/rear/points", "--no-jsonl", "--out", tmp_path / "o")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [f"{f}.npz" for f in rear.frames]


def test_a_bag_without_pointcloud2_is_one_clear_error(tmp_path):
    T = STORE.types
    msg = T["std_msgs/msg/String"](data="hello")
    path = write_bag(tmp_path / "chat", "ros1", {"/chatter": [(T0, msg, "std_msgs/msg/String")]})
    with pytest.raises(InputError, match=r"chat.bag: no sensor_msgs/msg/PointCloud2 topic in the bag \(topics: "
                                         r"/chatter \(std_msgs/msg/String\)\)"):
        open_input(str(path))
    code, out, err = delis("run", path, "--no-jsonl", "--out", tmp_path / "o")
    assert code == 2 and err.count("\n") == 1 and "no sensor_msgs/msg/PointCloud2 topic" in err


@pytest.mark.parametrize("kind", ["ros1", "mcap-file"])
def test_a_truncated_bag_is_a_clear_error_naming_the_file(tmp_path, kind):
    msgs = [(T0 + i, cloud_msg(synthetic_scan(i), T0 + i), PC2) for i in range(2)]
    if kind == "ros1":
        path = write_bag(tmp_path / "cut", "ros1", {"/p": msgs})
    else:
        folder = write_bag(tmp_path / "cutdir", "mcap", {"/p": msgs})
        path = tmp_path / "cut.mcap"
        path.write_bytes(next(folder.glob("*.mcap")).read_bytes())
        assert len(RosBag(path)) == 2   # whole, it reads
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=rf"{path.name}: cannot read the bag"):
        RosBag(path)
    code, out, err = delis("segment", path)
    assert code == 2 and str(path) in err and "Traceback" not in err and err.count("\n") == 1


def test_detections_mcap_reads_back_with_the_boxes_classes_scores_and_tracks(tmp_path):
    pytest.importorskip("mcap", reason="writing the detections MCAP needs mcap: pip install 'delis[mcap]'")
    from mcap.reader import make_reader

    from delis.io.mcap_out import DetectionsMcap, write_detections_mcap

    det = Detector()
    results = [det.detect(synthetic_scan(i), frame=f"{i:06d}") for i in range(2)]
    assert all(len(r) >= 3 for r in results)
    tracks = [None, np.arange(len(results[1])) + 7]
    path = tmp_path / "det.mcap"
    assert write_detections_mcap(path, results, stamps_ns=[T0, T0 + 100_000_000], track_ids=tracks) == 2
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert [s.name for s in summary.schemas.values()] == ["foxglove.SceneUpdate"]
        assert [(c.topic, c.message_encoding) for c in summary.channels.values()] == [("/delis/detections", "json")]
        schema = json.loads(next(iter(summary.schemas.values())).data)
        got = [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages()]
    try:   # every message fits the schema the file declares (Foxglove's field names; every primitive list)
        import jsonschema
    except ImportError:
        jsonschema = None
    if jsonschema is not None:
        for _, upd in got:
            jsonschema.validate(upd, schema, cls=jsonschema.Draft202012Validator)
    assert set(schema["$defs"]["SceneEntity"]["required"]) >= {"cubes", "texts", "arrows", "models", "metadata"}
    assert [t for t, _ in got] == [T0, T0 + 100_000_000]
    for (t, upd), segs, tr in zip(got, results, tracks):
        assert upd["deletions"][0]["type"] == 1
        ents = upd["entities"]
        assert len(ents) == len(segs)
        names = np.asarray(segs.class_names)[segs.class_ids]
        for k, e in enumerate(ents):
            cube = e["cubes"][0]
            x, y, z, l, w, h, yaw = segs.boxes[k].astype(np.float64)
            p, q, s = cube["pose"]["position"], cube["pose"]["orientation"], cube["size"]
            assert np.allclose([p["x"], p["y"], p["z"], s["x"], s["y"], s["z"]], [x, y, z, l, w, h])
            assert np.isclose(2 * np.arctan2(q["z"], q["w"]), yaw)
            meta = {m["key"]: m["value"] for m in e["metadata"]}
            assert meta["class"] == names[k] and np.isclose(float(meta["score"]), segs.scores[k], atol=1e-4)
            assert e["texts"][0]["text"].startswith(f"{names[k]} {segs.scores[k]:.2f}")
            assert e["timestamp"] == {"sec": t // 10**9, "nsec": t % 10**9} and e["frame_id"] == "velodyne"
            if tr is None:
                assert "track" not in meta and e["id"] == f"{segs.frame}/{k}"
            else:
                assert meta["track"] == str(tr[k]) and e["id"] == f"track/{tr[k]}"
                assert e["texts"][0]["text"].endswith(f"#{tr[k]}")
    assert path.stat().st_mode & 0o777 == 0o666 & ~_umask()   # as open() makes it, not mkstemp's 0600
    assert [p.name for p in tmp_path.iterdir()] == ["det.mcap"]   # no temporary file left
    with pytest.raises(OutputExistsError, match="output exists"):
        write_detections_mcap(path, results)
    with pytest.raises(RuntimeError, match="boom"):   # an error while writing leaves nothing behind
        with DetectionsMcap(tmp_path / "half.mcap") as w:
            w.add(results[0])
            raise RuntimeError("boom")
    assert [p.name for p in tmp_path.iterdir()] == ["det.mcap"]


@pytest.mark.slow
def test_run_mcap_option_writes_the_scans_stamps_and_frame(tmp_path):
    pytest.importorskip("mcap", reason="writing the detections MCAP needs mcap: pip install 'delis[mcap]'")

    msgs = [(T0 + i * 10**8, cloud_msg(synthetic_scan(i), T0 + i * 10**8, frame="os_sensor"), PC2) for i in range(2)]
    path = write_bag(tmp_path / "b", "sqlite3", {"/points": msgs})
    out = tmp_path / "det.mcap"
    code, jl, err = delis("run", path, "--mcap", out)
    assert code == 0, err
    records = [json.loads(line) for line in jl.splitlines()]
    got = read_mcap(out)
    assert [t for t, _ in got] == [t for t, _, _ in msgs]
    ents = [e for _, u in got for e in u["entities"]]
    assert len(ents) == len(records) and {e["frame_id"] for e in ents} == {"os_sensor"}
    for e, r in zip(ents, records):
        meta = {m["key"]: m["value"] for m in e["metadata"]}
        assert meta["class"] == r["class"] and meta["frame"] == r["frame"]
        # the JSON Lines round to mm
        assert np.allclose([e["cubes"][0]["pose"]["position"][a] for a in "xyz"], r["box"]["center"], atol=6e-4)
    code, _, err = delis("run", path, "--mcap", out)
    assert code == 3 and "output exists" in err


@pytest.mark.slow
def test_track_mcap_option_writes_the_bag_s_stamps_and_frame_with_track_ids(tmp_path):
    pytest.importorskip("mcap", reason="writing the detections MCAP needs mcap: pip install 'delis[mcap]'")

    # one scene three times (a parked sensor): each cluster keeps its track
    msgs = [(T0 + i * 10**8, cloud_msg(synthetic_scan(0), T0 + i * 10**8, frame="os_sensor"), PC2) for i in range(3)]
    path = write_bag(tmp_path / "b", "sqlite3", {"/points": msgs})
    out = tmp_path / "det.mcap"
    code, jl, err = delis("track", path, "--mcap", out)
    assert code == 0, err
    records = [json.loads(line) for line in jl.splitlines()]
    got = read_mcap(out)
    assert [t for t, _ in got] == [t for t, _, _ in msgs]
    t2 = T0 + 2 * 10**8
    assert {str(e["timestamp"]) for e in got[2][1]["entities"]} == {str({"sec": t2 // 10**9, "nsec": t2 % 10**9})}
    ents = [e for _, u in got for e in u["entities"]]
    assert len(ents) == len(records) and {e["frame_id"] for e in ents} == {"os_sensor"}
    for e, r in zip(ents, records):
        meta = {m["key"]: m["value"] for m in e["metadata"]}
        assert (meta["frame"], meta["class"], int(meta["track"])) == (r["frame"], r["class"], r["track_id"])
        assert e["id"] == f"track/{r['track_id']}"
    ids = [{e["id"] for e in u["entities"]} for _, u in got]
    assert ids[0] == ids[1] == ids[2]
    code, _, err = delis("track", path, "--mcap", out)
    assert code == 3 and "output exists" in err
