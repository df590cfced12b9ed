"""Issue 24, item 6: the API writes what the CLI writes. ``Detector.run(inputs, out=DIR)`` and
``Segments.save(DIR)`` give the very bytes of ``delis run INPUTS --out DIR`` (npz, KITTI .txt, JSON
Lines), refuse to overwrite unless asked, and ``kitti_misc=False`` / ``--no-kitti-misc`` leave the
Misc lines out of the .txt and nothing else.

The npz keeps the scan's absolute path (``source``), so both sides read the same absolute input
path; nothing else in the files depends on when or where they were written (fixed zip dates)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import delis
from delis.errors import OutputExistsError

from conftest import REPO, SAMPLE

FRAMES = ("000000", "000001", "000002")
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(
    os.pathsep) if p])}


def delis_cli(*args, cwd=None):
    p = subprocess.run([sys.executable, "-m", "delis", *map(str, args)], capture_output=True, env=ENV, cwd=cwd,
                       timeout=300)
    assert p.returncode == 0, p.stderr.decode()
    return p.stdout


def files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """``delis run sample_data --out DIR`` (its stdout: the JSON Lines), run from another folder."""
    d = tmp_path_factory.mktemp("cli")
    jsonl = delis_cli("run", SAMPLE, "--out", d / "out", cwd=d)
    nomisc = delis_cli("run", SAMPLE, "--out", d / "nomisc", "--no-kitti-misc", "--no-jsonl", cwd=d)
    assert nomisc == b""
    return d / "out", jsonl, d / "nomisc"


@pytest.mark.slow
def test_detector_run_writes_the_bytes_delis_run_writes(tmp_path, cli_run):
    out, jsonl, _ = cli_run
    want = files(out)
    assert sorted(want) == sorted(f"{f}.{e}" for f in FRAMES for e in ("npz", "txt"))
    report = delis.Detector().run(SAMPLE, out=tmp_path / "api", jsonl=tmp_path / "api.jsonl")
    assert files(tmp_path / "api") == want
    assert (tmp_path / "api.jsonl").read_bytes() == jsonl
    assert report.done == 3 and report.skipped == 0 and not report.failed
    assert sum(report.classes.values()) == len(jsonl.splitlines())
    assert report.summary.startswith("delis: 3 scans done, 0 skipped (output exists), 0 failed; ")
    # a stream gets the same lines; a list of inputs (one scan file here) is taken too
    import io

    buf = io.StringIO()
    delis.Detector().run([SAMPLE / "velodyne" / "000001.bin"], out=tmp_path / "one", jsonl=buf)
    assert files(tmp_path / "one") == {k: v for k, v in want.items() if k.startswith("000001")}
    assert buf.getvalue().encode() == b"".join(ln + b"\n" for ln in jsonl.splitlines() if b'"000001"' in ln)


@pytest.mark.slow
def test_segments_save_writes_the_same_files(tmp_path, cli_run):
    out, jsonl, _ = cli_run
    det = delis.Detector()
    for f in FRAMES:
        segs = det.detect(delis.read_scan(SAMPLE, frame=f))
        paths = segs.save(tmp_path, formats=("npz", "kitti", "jsonl"))
        assert [Path(p).name for p in paths] == [f"{f}.npz", f"{f}.txt", f"{f}.jsonl"]
    got = files(tmp_path)
    assert b"".join(got.pop(f"{f}.jsonl") for f in FRAMES) == jsonl
    assert got == files(out)
    # a path given to detect() is kept absolute, as `delis run` keeps it
    segs = det.detect(os.path.relpath(SAMPLE / "velodyne" / "000002.bin"))
    segs.save(tmp_path / "rel")
    assert files(tmp_path / "rel") == {k: v for k, v in files(out).items() if k.startswith("000002")}


@pytest.mark.slow
def test_segments_save_of_unclassified_segments_is_what_delis_segment_writes(tmp_path):
    delis_cli("segment", SAMPLE, "--out", tmp_path / "cli", "--no-jsonl")
    det = delis.Detector()
    for f in FRAMES:
        assert det.segment(delis.read_scan(SAMPLE, frame=f)).save(tmp_path / "api", formats="npz") == [
            str(tmp_path / "api" / f"{f}.npz")]
    assert files(tmp_path / "api") == files(tmp_path / "cli")


@pytest.mark.slow
def test_existing_outputs_are_refused_unless_asked(tmp_path, cli_run):
    out, _, _ = cli_run
    det = delis.Detector()
    det.run(SAMPLE, out=tmp_path)
    (tmp_path / "000001.txt").write_text("mine\n")
    with pytest.raises(OutputExistsError, match="000000.npz"):
        det.run(SAMPLE, out=tmp_path)
    assert (tmp_path / "000001.txt").read_text() == "mine\n"       # nothing written
    report = det.run(SAMPLE, out=tmp_path, skip_existing=True)
    assert (report.done, report.skipped) == (0, 3)
    det.run(SAMPLE, out=tmp_path, overwrite=True)
    assert files(tmp_path) == files(out)
    with pytest.raises(delis.errors.ConfigError):
        det.run(SAMPLE, out=tmp_path, overwrite=True, skip_existing=True)
    with pytest.raises(delis.errors.ConfigError, match="nothing to write"):
        det.run(SAMPLE)
    # a JSON Lines file that exists is refused as well, and left as it was
    (tmp_path / "d.jsonl").write_text("old\n")
    with pytest.raises(OutputExistsError, match="d.jsonl"):
        det.run(SAMPLE, out=tmp_path / "new", jsonl=tmp_path / "d.jsonl")
    assert (tmp_path / "d.jsonl").read_text() == "old\n" and not (tmp_path / "new").exists()

    segs = det.detect(delis.read_scan(SAMPLE, frame="000000"))
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "000000.txt").write_text("mine\n")
    with pytest.raises(OutputExistsError, match="000000.txt"):
        segs.save(tmp_path / "s")
    assert sorted(os.listdir(tmp_path / "s")) == ["000000.txt"]    # checked before anything is written
    segs.save(tmp_path / "s", overwrite=True)
    assert files(tmp_path / "s") == {k: v for k, v in files(out).items() if k.startswith("000000")}
    with pytest.raises(delis.errors.ConfigError, match="formats"):
        segs.save(tmp_path / "s", formats=("npz", "csv"))


@pytest.mark.slow
def test_kitti_misc_off_leaves_out_the_misc_lines_and_nothing_else(tmp_path, cli_run):
    out, _, nomisc = cli_run
    delis.Detector().run(SAMPLE, out=tmp_path / "api", kitti_misc=False)
    assert files(tmp_path / "api") == files(nomisc)
    n_misc = 0
    for f in FRAMES:
        full = (out / f"{f}.txt").read_text().splitlines()
        kept = (nomisc / f"{f}.txt").read_text().splitlines()
        assert kept == [ln for ln in full if not ln.startswith("Misc ")]
        assert not any(ln.startswith("Misc ") for ln in kept) and kept
        n_misc += len(full) - len(kept)
        assert (nomisc / f"{f}.npz").read_bytes() == (out / f"{f}.npz").read_bytes()   # the npz keeps them all
    assert n_misc > 0
    segs = delis.Detector().detect(delis.read_scan(SAMPLE, frame="000000"))
    segs.save(tmp_path / "s", kitti_misc=False)
    assert (tmp_path / "s" / "000000.txt").read_bytes() == (nomisc / "000000.txt").read_bytes()
    assert [o.to_line() for o in segs.to_kitti(misc=False)] == (nomisc / "000000.txt").read_text().splitlines()


def test_run_stopped_before_its_first_scan_leaves_no_mcap(tmp_path):
    """`delis run --mcap` (here through Detector.run, the same batch): refused because the npz
    exist, it writes no MCAP; stopped by a bad scan, it keeps an existing one as it was, even with
    overwrite."""
    pytest.importorskip("mcap", reason="writing the detections MCAP needs mcap: pip install 'delis[mcap]'")
    from delis.errors import InputError

    det, scan, mcap = delis.Detector(), SAMPLE / "velodyne" / "000000.bin", tmp_path / "d.mcap"
    det.run(scan, tmp_path / "o")
    with pytest.raises(OutputExistsError, match="output exists"):
        det.run(scan, tmp_path / "o", mcap=mcap)
    assert not mcap.exists()
    assert det.run(scan, mcap=mcap).done == 1
    before = mcap.read_bytes()
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"12345")     # not a whole number of points
    with pytest.raises(InputError):
        det.run(bad, mcap=mcap, overwrite=True)
    assert mcap.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.bin", "d.mcap", "o"]
