"""Batches: --jobs and Ray give the bytes of --jobs 1, the summary, the output rules, Ctrl-C, umask."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import CALIB_TEXT, synthetic_scan, unblock_fifo, write_object_root

from conftest import REPO



def delis(*args, umask=None, input=None, env=None):
    kw = {"preexec_fn": (lambda: os.umask(umask))} if umask is not None else {}
    p = subprocess.run([sys.executable, "-m", "delis", *map(str, args)], capture_output=True, text=input is None,
                       input=input, env=env, **kw)
    return p.returncode, p.stdout, p.stderr


def _scans(tmp_path, n=6, calib=True) -> Path:
    scans = {f"{i:06d}": synthetic_scan(i) for i in range(n)}
    return write_object_root(tmp_path / "root", scans, CALIB_TEXT if calib else None)


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


@pytest.mark.slow
@pytest.mark.parametrize("cmd", ["segment", "run"])
def test_jobs_give_the_bytes_of_one_job_and_the_json_lines_in_input_order(tmp_path, cmd):
    root = _scans(tmp_path)
    code1, out1, err1 = delis(cmd, root, "--out", tmp_path / "j1")
    code2, out2, err2 = delis(cmd, root, "--out", tmp_path / "j2", "--jobs", "2")
    assert code1 == 0 and code2 == 0, err1 + err2
    a, b = _files(tmp_path / "j1"), _files(tmp_path / "j2")
    assert len(a) == (12 if cmd == "run" else 6) and a == b
    assert out1 == out2
    frames = [json.loads(line)["frame"] for line in out2.splitlines()]
    assert frames == sorted(frames) and len(set(frames)) == 6
    assert "on 2 workers" in err2
    if cmd == "segment":   # --jobs 0: every core
        code0, out0, _ = delis(cmd, root, "--out", tmp_path / "j0", "--jobs", "0")
        assert code0 == 0 and _files(tmp_path / "j0") == a and out0 == out1


@pytest.mark.slow
def test_the_summary_counts_done_skipped_failed_classes_and_time(tmp_path):
    root = _scans(tmp_path, 3)
    code, _, err = delis("run", root, "--out", tmp_path / "o", "--no-jsonl", "--jobs", "2")
    assert code == 0, err
    line = err.strip().splitlines()[-1]
    m = re.match(r"delis: 3 scans done, 0 skipped \(output exists\), 0 failed; (\d+) clusters \((.*)\); "
                 r"([\d.]+) s, ([\d.]+) scans/s on 2 workers$", line)
    assert m, line
    per = dict((c, int(n)) for c, n in (p.rsplit(" ", 1) for p in m.group(2).split(", ")))
    assert sum(per.values()) == int(m.group(1)) == 9 and set(per) <= {"Car", "Pedestrian", "Cyclist", "Misc"}
    # resume with --skip-existing and --jobs: the 3 done are skipped, a new one is done
    synthetic_scan(7).tofile(root / "velodyne" / "000007.bin")
    (root / "calib" / "000007.txt").write_text(CALIB_TEXT)
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "o").iterdir()}
    code, _, err = delis("run", root, "--out", tmp_path / "o", "--no-jsonl", "--jobs", "2", "--skip-existing")
    assert code == 0 and "1 scans done, 3 skipped (output exists), 0 failed" in err
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())
    assert (tmp_path / "o" / "000007.npz").exists()


@pytest.mark.slow
def test_keep_going_with_jobs(tmp_path):
    root = _scans(tmp_path, 4)
    (root / "velodyne" / "000002.bin").write_bytes(b"\0" * 17)
    code, out, err = delis("segment", root, "--out", tmp_path / "o", "--jobs", "2", "--keep-going")
    assert code == 1 and "000002.bin" in err and "3 scans done, 0 skipped (output exists), 1 failed" in err
    assert sorted(os.listdir(tmp_path / "o")) == ["000000.npz", "000001.npz", "000003.npz"]
    assert [json.loads(x)["frame"] for x in out.splitlines()][::3] == ["000000", "000001", "000003"]
    code, _, err = delis("segment", root, "--out", tmp_path / "stop", "--jobs", "2")
    assert code == 2 and "000002.bin" in err and not (tmp_path / "stop" / "000003.npz").exists()


def test_duplicate_frames_are_found_before_anything_is_written(tmp_path):
    """Defect 9: ``segment a.bin a.bin`` wrote a.npz, then failed."""
    f = tmp_path / "a.bin"
    synthetic_scan().tofile(f)
    for jobs in ("1", "2"):
        code, _, err = delis("segment", f, f, "--out", tmp_path / "d", "--jobs", jobs)
        assert code == 3 and "same frame id" in err and "a.bin" in err
        assert not (tmp_path / "d").exists() or not list((tmp_path / "d").iterdir())


@pytest.mark.slow
def test_frame_names_a_scan_from_standard_input(tmp_path):
    """Defect 10: standard input was always ``stdin``."""
    pts = synthetic_scan()
    p = subprocess.run([sys.executable, "-m", "delis", "segment", "-", "--frame", "000042", "--out",
                        str(tmp_path / "o")], input=pts.tobytes(), capture_output=True)
    assert p.returncode == 0, p.stderr
    assert os.listdir(tmp_path / "o") == ["000042.npz"]
    assert {json.loads(x)["frame"] for x in p.stdout.decode().splitlines()} == {"000042"}
    assert str(np.load(tmp_path / "o" / "000042.npz")["frame"]) == "000042"
    root = _scans(tmp_path, 2)
    code, _, err = delis("segment", root, "--frame", "x")
    assert code == 2 and "--frame names a single scan" in err


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_outputs_respect_the_umask(tmp_path, mask):
    """Defect 1: segment, classify and run wrote 0600 whatever the umask (all through atomic_write)."""
    root = _scans(tmp_path, 1)
    code, _, err = delis("run", root, "--out", tmp_path / "o", "--no-jsonl", umask=mask)
    assert code == 0, err
    files = list((tmp_path / "o").iterdir())
    assert len(files) == 2
    for p in files:
        assert p.stat().st_mode & 0o777 == 0o666 & ~mask, (p, oct(p.stat().st_mode))


def test_no_calib_means_no_txt_and_a_warning(tmp_path):
    """Defect 11 (second half): a scan without calib got no .txt, silently."""
    root = _scans(tmp_path, 2, calib=False)
    code, _, err = delis("run", root / "velodyne", "--out", tmp_path / "o", "--no-jsonl")
    assert code == 0, err
    assert sorted(os.listdir(tmp_path / "o")) == ["000000.npz", "000001.npz"]
    assert "warning" in err and "000000.bin" in err and "no calib" in err and ".txt" in err
    assert err.count("no calib") == 1          # said once, not once a scan


@pytest.mark.slow
def test_ctrl_c_in_run_leaves_no_partial_file_and_says_how_many_finished(tmp_path):
    """Defect 13 (second half), and --jobs: Ctrl-C leaves whole files only.

    The last scan is a named pipe, whose reader waits until it is opened for writing: the batch
    cannot end before Ctrl-C reaches it (issue 21, item 13: it used to, now and then). Ctrl-C is
    sent once two scans are written; then the pipe is opened, so that a worker waiting on it ends."""
    scans = {f"{i:06d}": synthetic_scan(i) for i in range(40)}
    root = write_object_root(tmp_path / "root", scans, CALIB_TEXT)
    fifo = root / "velodyne" / "000039.bin"
    fifo.unlink()
    os.mkfifo(fifo)
    out = tmp_path / "o"
    for jobs in ("1", "2"):
        p = subprocess.Popen([sys.executable, "-m", "delis", "run", str(root), "--out", str(out / jobs),
                              "--no-jsonl", "--jobs", jobs], stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.time() + 120
            while (time.time() < deadline and p.poll() is None
                   and len(list((out / jobs).glob("*.txt")) if (out / jobs).exists() else []) < 2):
                time.sleep(0.05)
            p.send_signal(signal.SIGINT)
            while p.poll() is None and time.time() < deadline:
                unblock_fifo(fifo)
                time.sleep(0.05)
            _, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:   # hung: leave no process behind
                p.kill()
        assert p.returncode == 130, err
        m = re.search(r"interrupted: (\d+) of 40 scans finished", err)
        assert m, err
        assert "Aborted" not in err and "Traceback" not in err, err   # issue 21, item 16
        names = os.listdir(out / jobs)
        assert not [n for n in names if n.endswith(".part") or n.startswith(".")], names
        npz = sorted(n for n in names if n.endswith(".npz"))
        assert len(npz) == int(m.group(1)) >= 2 and len(npz) < 40
        assert sorted(n for n in names if n.endswith(".txt")) == [n[:-4] + ".txt" for n in npz]
        for n in npz:
            assert "labels" in np.load(out / jobs / n).files     # every file whole
        # and the rest is done by a rerun with --skip-existing
    fifo.unlink()
    scans["000039"].tofile(fifo)
    code, _, err = delis("run", root, "--out", out / "2", "--no-jsonl", "--jobs", "2", "--skip-existing")
    assert code == 0 and f"{40 - len(npz)} scans done, {len(npz)} skipped" in err


@pytest.mark.slow
def test_the_readme_main_job_is_quiet_and_runs_twice(tmp_path):
    """Defect 2: the quick start printed 337 JSON lines, and a second run failed with 'output exists'."""
    text = (REPO / "README.md").read_text()
    block = re.search(r"## Quick start.*?```bash\n(.*?)```", text, re.S).group(1)
    main = [line for line in block.splitlines() if "delis run" in line]
    assert len(main) == 1, block
    cmd = main[0].split("&&")[-1].strip().split()
    assert cmd[:2] == ["delis", "run"]
    summaries = []
    for _ in range(2):   # in a folder where sample_data is a link to the repository's
        p = subprocess.run([sys.executable, "-m", "delis", *cmd[1:]], cwd=tmp_path, capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
        assert p.returncode == 0, p.stderr
        assert p.stdout == ""
        summaries.append(p.stderr.strip().splitlines()[-1])
    assert re.match(r"delis: 3 scans done, 0 skipped \(output exists\), 0 failed; \d+ clusters \(Car \d+",
                    summaries[0]), summaries[0]
    assert summaries[1].startswith("delis: 0 scans done, 3 skipped (output exists), 0 failed"), summaries[1]


@pytest.fixture(autouse=True)
def _sample_data_link(tmp_path):
    (tmp_path / "sample_data").symlink_to(REPO / "sample_data")


@pytest.mark.slow
def test_ray_gives_the_bytes_of_one_job(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'delis[ray]')")
    root = _scans(tmp_path, 3)
    code1, out1, err1 = delis("run", root, "--out", tmp_path / "j1")
    code2, out2, err2 = delis("run", root, "--out", tmp_path / "ray", "--executor", "ray", "--jobs", "2")
    assert code1 == 0 and code2 == 0, err2
    assert _files(tmp_path / "j1") == _files(tmp_path / "ray") and out1 == out2
    assert "3 scans done" in err2 and "on 2 workers" in err2
    code, _, err = delis("segment", root, "--ray-address", "127.0.0.1:1")
    assert code == 2 and "--executor ray" in err


def test_the_readme_says_how_to_get_the_cpu_build_of_torch():
    """Defect 14: the torch note only held on this machine."""
    text = (REPO / "README.md").read_text()
    quick = text[text.index("## Quick start"):text.index("## Commands")]
    assert "pip install torch --index-url https://download.pytorch.org/whl/cpu" in quick


def test_segment_of_one_scan_imports_no_torch_ray_hdbscan_or_pykitti(tmp_path):
    f = tmp_path / "000001.bin"
    synthetic_scan().tofile(f)
    code = ("import sys\nfrom delis.cli import main\n"
            "try:\n    main(['segment', sys.argv[1], '--out', sys.argv[2], '--no-jsonl'])\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "print(sorted(m for m in ('torch', 'ray', 'hdbscan', 'pykitti') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code, str(f), str(tmp_path / "o")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]" and (tmp_path / "o" / "000001.npz").exists()


@pytest.mark.slow
def test_classify_with_jobs_gives_the_bytes_of_one_job(tmp_path):
    root = _scans(tmp_path, 4)
    assert delis("segment", root, "--out", tmp_path / "segs", "--no-jsonl")[0] == 0
    segs = sorted(str(p) for p in (tmp_path / "segs").glob("*.npz"))
    code1, out1, err1 = delis("classify", *segs, "--out", tmp_path / "c1")
    code2, out2, err2 = delis("classify", *segs, "--out", tmp_path / "c2", "--jobs", "2")
    assert code1 == 0 and code2 == 0, err1 + err2
    assert _files(tmp_path / "c1") == _files(tmp_path / "c2") and len(_files(tmp_path / "c1")) == 8
    assert out1 == out2 and "4 files done" in err2 and "on 2 workers" in err2
