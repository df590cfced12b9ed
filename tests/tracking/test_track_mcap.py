"""`delis track --mcap`: the tracked detections as an MCAP for Foxglove (delis/io/mcap_out.py), read
back with the mcap reader and checked against the npz and JSON Lines of the same run; and the
rules of `delis run --mcap` it shares (nothing replaced without --overwrite, whole files only)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLE, delis, read_mcap, small_drive, synthetic_scan, unblock_fifo
from test_track import CALIB, small_tracking

pytest.importorskip("mcap", reason="writing the detections MCAP needs mcap: pip install 'delis[mcap]'")


def meta(entity: dict) -> dict:
    return {m["key"]: m["value"] for m in entity["metadata"]}


def assert_mcap_matches_npz(got, out: Path, min_score: float = 0.0) -> None:
    """One update per npz, in frame order, 0.1 s apart; one entity per cluster scoring at least
    ``min_score``, with the npz's box, class, score and track id."""
    npz = sorted(out.glob("*.npz"))
    assert len(got) == len(npz) >= 2
    assert [t for t, _ in got] == [i * 100_000_000 for i in range(len(npz))]
    for (_, upd), f in zip(got, npz):
        z = np.load(f)
        names = z["class_names"][z["class_ids"]]
        keep = np.flatnonzero(z["scores"] >= min_score)
        ents = upd["entities"]
        assert len(ents) == len(keep) and upd["deletions"][0]["type"] == 1
        for e, k in zip(ents, keep):
            m, tid = meta(e), int(z["track_ids"][k])
            assert m["frame"] == f.stem and m["cluster"] == str(k)
            assert e["id"] == f"track/{tid}" and m["track"] == str(tid)
            assert e["texts"][0]["text"] == f"{names[k]} {z['scores'][k]:.2f} #{tid}"
            assert m["class"] == names[k] and np.isclose(float(m["score"]), z["scores"][k], atol=1e-4)
            p = e["cubes"][0]["pose"]["position"]
            assert np.allclose([p["x"], p["y"], p["z"]], z["boxes"][k][:3])


@pytest.mark.slow
def test_track_mcap_holds_each_scan_s_clusters_with_the_npz_and_jsonl_track_ids(tmp_path):
    out, det = tmp_path / "out", tmp_path / "det.mcap"
    args = ("track", SAMPLE, "--out", out, "--mcap", det, "--min-score", "0.7")
    code, jl, err = delis(*args)
    assert code == 0, err
    got = read_mcap(det)
    assert_mcap_matches_npz(got, out, min_score=0.7)
    n_clusters = sum(len(np.load(f)["scores"]) for f in out.glob("*.npz"))
    assert 0 < sum(len(u["entities"]) for _, u in got) < n_clusters    # --min-score left some out
    tracks = {(r["frame"], r["cluster"]): r["track_id"] for r in map(json.loads, jl.splitlines())}
    assert len(tracks) == n_clusters
    for _, u in got:
        for e in u["entities"]:
            m = meta(e)
            assert tracks[m["frame"], int(m["cluster"])] == int(m["track"])
    assert len({e["id"] for _, u in got for e in u["entities"]}) < sum(len(u["entities"]) for _, u in got)  # tracked
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]    # no temporary file left

    # an existing MCAP is refused, and left as it was
    before = det.read_bytes()
    det_only = tmp_path / "o2"
    code, _, err = delis("track", SAMPLE, "--out", det_only, "--mcap", det, "--no-jsonl")
    assert code == 3 and "output exists" in err and str(det) in err and "--overwrite" in err
    assert det.read_bytes() == before and not det_only.exists()
    # refused for the npz: no MCAP is left behind either (nothing was written)
    fresh = tmp_path / "fresh.mcap"
    code, _, err = delis("track", SAMPLE, "--out", out, "--mcap", fresh, "--no-jsonl")
    assert code == 3 and "output exists" in err and not fresh.exists()
    # --overwrite replaces both, with the same detections
    code, _, err = delis(*args, "--overwrite", "--no-jsonl")
    assert code == 0, err
    assert read_mcap(det) == got


@pytest.mark.slow
def test_track_offline_mcap_without_out_has_the_final_classes_of_the_jsonl(tmp_path):
    det = tmp_path / "det.mcap"
    code, jl, err = delis("track", SAMPLE, "--offline", "--mcap", det)
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["det.mcap"]      # no --out: no npz anywhere
    recs = [json.loads(line) for line in jl.splitlines()]
    got = read_mcap(det)
    assert len(got) == 3 and [t for t, _ in got] == [0, 100_000_000, 200_000_000]
    ents = [e for _, u in got for e in u["entities"]]
    assert len(ents) == len(recs) > 0
    classes: dict[int, set] = {}
    for e, r in zip(ents, recs):
        m = meta(e)
        assert (m["frame"], int(m["cluster"])) == (r["frame"], r["cluster"])
        assert int(m["track"]) == r["track_id"] and e["id"] == f"track/{r['track_id']}"
        assert m["class"] == r["class"] and np.isclose(float(m["score"]), r["score"], atol=1e-4)
        classes.setdefault(r["track_id"], set()).add(m["class"])
    assert all(len(c) == 1 for c in classes.values())       # offline: one class a track, in every scan
    # the JSON Lines alone (no --out, no --mcap) work too; nothing at all to write is a usage error
    code, jl2, err = delis("track", SAMPLE, "--offline")
    assert code == 0 and jl2 == jl, err
    code, _, err = delis("track", SAMPLE, "--no-jsonl")
    assert code == 2 and "nothing to write" in err


@pytest.mark.slow
def test_track_offline_mcap_of_two_sequences_has_each_in_turn_with_its_final_classes(tmp_path):
    root = tmp_path / "training"
    (root / "calib").mkdir(parents=True)
    for seq in ("0003", "0004"):
        (root / "velodyne" / seq).mkdir(parents=True)
        (root / "calib" / f"{seq}.txt").write_text(CALIB)
        for f in range(2):     # one scene twice a sequence, another in each sequence
            synthetic_scan(int(seq)).tofile(root / "velodyne" / seq / f"{f:06d}.bin")
    out, det = tmp_path / "out", tmp_path / "det.mcap"
    code, jl, err = delis("track", root, "--out", out, "--offline", "--mcap", det)
    assert code == 0, err
    got = read_mcap(det)
    assert_mcap_matches_npz(got, out)
    assert [meta(u["entities"][0])["frame"] for _, u in got] == ["0003_000000", "0003_000001",
                                                                  "0004_000000", "0004_000001"]
    recs = [json.loads(line) for line in jl.splitlines()]
    ents = [e for _, u in got for e in u["entities"]]
    assert [(r["frame"], r["cluster"], r["track_id"], r["class"]) for r in recs] == \
        [(meta(e)["frame"], int(meta(e)["cluster"]), int(meta(e)["track"]), meta(e)["class"]) for e in ents]
    for i in (0, 2):       # the scene again: the same tracks, named alike
        assert [e["id"] for e in got[i][1]["entities"]] == [e["id"] for e in got[i + 1][1]["entities"]]
        assert [meta(e)["class"] for e in got[i][1]["entities"]] == [meta(e)["class"] for e in got[i + 1][1]["entities"]]
    assert sorted(p.name for p in (out / "kitti_tracking").iterdir()) == ["0003.txt", "0004.txt"]


@pytest.mark.slow
@pytest.mark.realdata
def test_track_offline_mcap_on_real_frames_equals_the_rewritten_npz(tmp_path):
    root = small_tracking(tmp_path, n=3)
    out, det = tmp_path / "out", tmp_path / "det.mcap"
    code, _, err = delis("track", f"{root}#0006", "--out", out, "--offline", "--mcap", det, "--no-jsonl")
    assert code == 0, err
    got = read_mcap(det)
    assert_mcap_matches_npz(got, out)      # the npz hold the offline classes; so does the MCAP
    assert [meta(u["entities"][0])["frame"] for _, u in got] == ["0006_000000", "0006_000001", "0006_000002"]
    classes: dict[str, set] = {}
    for _, u in got:
        for e in u["entities"]:
            classes.setdefault(e["id"], set()).add(meta(e)["class"])
    assert all(len(c) == 1 for c in classes.values())
    assert {"Car"} in classes.values()
    assert (out / "kitti_tracking" / "0006.txt").exists()


@pytest.mark.slow
def test_ctrl_c_in_track_keeps_the_scans_written_in_a_whole_mcap(tmp_path):
    """The last scan is a named pipe, so the batch cannot end before Ctrl-C reaches it (as the
    Ctrl-C test of `delis run`); Ctrl-C is sent once two scans are written."""
    folder = tmp_path / "scans"
    folder.mkdir()
    for i in range(30):
        synthetic_scan(i).tofile(folder / f"{i:06d}.bin")
    fifo = folder / "000030.bin"
    os.mkfifo(fifo)
    out, det = tmp_path / "o", tmp_path / "det.mcap"
    p = subprocess.Popen([sys.executable, "-m", "delis", "track", str(folder), "--out", str(out), "--mcap", str(det),
                          "--no-jsonl"], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and p.poll() is None and len(list(out.glob("*.npz")) if out.exists() else []) < 2:
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        while p.poll() is None and time.time() < deadline:
            unblock_fifo(fifo)   # a reader waiting on the pipe goes on
            time.sleep(0.05)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert not [n.name for n in tmp_path.iterdir() if n.name.startswith(".")]     # no .part left
    assert_mcap_matches_npz(read_mcap(det), out)     # every scan written, and only those


def test_raw_drive_stamps_are_the_velodyne_timestamps_to_the_ns(tmp_path):
    from delis.io.raw import read_velo_stamps

    f = tmp_path / "timestamps.txt"
    f.write_text("2011-09-26 13:02:25.951199337\n2011-09-26 13:02:26.054281661\n2011-09-26 13:02:26.5\n")
    assert read_velo_stamps(f, ["0000000000", "0000000002"]) == [1317042145951199337, 1317042146500000000]
    assert read_velo_stamps(f, ["0000000003"]) is None                  # no line for the scan
    assert read_velo_stamps(tmp_path / "none.txt", ["0000000000"]) is None
    f.write_text("2011-09-26 13:02:25.9511x\n")
    assert read_velo_stamps(f, ["0000000000"]) is None


@pytest.mark.slow
@pytest.mark.realdata
def test_run_and_track_mcap_of_a_raw_drive_keep_its_velodyne_times(tmp_path):
    from datetime import datetime, timezone

    drive = small_drive(tmp_path / "kitti", 3)
    lines = (drive / "velodyne_points" / "timestamps.txt").read_text().splitlines()[:3]
    want = [int(datetime.strptime(x[:19], "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc).timestamp()) * 10**9
            + int(x[20:29]) for x in lines]
    assert want[0] == 1317042145951199337     # 2011-09-26 13:02:25.951199337, as kitti2mcap stamps it
    for cmd in ("run", "track"):
        det = tmp_path / f"{cmd}.mcap"
        code, _, err = delis(cmd, drive, "--mcap", det, "--no-jsonl")
        assert code == 0, err
        got = read_mcap(det)
        assert [t for t, _ in got] == want
        e = got[1][1]["entities"][0]
        assert e["timestamp"] == {"sec": want[1] // 10**9, "nsec": want[1] % 10**9} and e["frame_id"] == "velodyne"
        assert ("track" in meta(e)) == (cmd == "track")
