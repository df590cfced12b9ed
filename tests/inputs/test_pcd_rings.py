"""A PCD's ring per point: from the row of an organised cloud (HEIGHT > 1, as Ouster scans are
written) or from a ``ring`` field; files written here at test time."""

import numpy as np

from delis.io.pcd import read_pcd, read_pcd_rings
from delis.io.readers import open_input


def _pcd(path, rec: np.ndarray, fields: str, sizes: str, types: str, width: int, height: int):
    head = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {sizes}\n"
            f"TYPE {types}\nCOUNT {' '.join('1' for _ in fields.split())}\nWIDTH {width}\nHEIGHT {height}\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {width * height}\nDATA binary\n")
    path.write_bytes(head.encode() + rec.tobytes())


def test_an_organised_pcd_gives_each_point_its_row_as_ring(tmp_path):
    rows, cols = 16, 64
    el = np.radians(np.linspace(15, -15, rows))[:, None]
    az = np.linspace(-np.pi, np.pi, cols, endpoint=False)[None, :]
    r = 10.0
    rec = np.zeros(rows * cols, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")])
    rec["x"] = (r * np.cos(el) * np.cos(az)).ravel()
    rec["y"] = (r * np.cos(el) * np.sin(az)).ravel()
    rec["z"] = (r * np.sin(el) * np.ones_like(az)).ravel()
    f = tmp_path / "os1.pcd"
    _pcd(f, rec, "x y z intensity", "4 4 4 4", "F F F F", cols, rows)
    pts, ring = read_pcd_rings(f)
    assert np.array_equal(pts, read_pcd(f)) and ring.dtype == np.int32
    assert np.array_equal(ring, np.repeat(np.arange(rows), cols))
    # the row is the beam: its elevation falls with the row
    elev = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    assert np.allclose([elev[ring == k].mean() for k in range(rows)], np.linspace(15, -15, rows), atol=1e-3)
    scan = open_input(str(f))[0]
    assert np.array_equal(scan.extra["ring"], ring)


def test_a_ring_field_wins_and_an_unorganised_cloud_has_none(tmp_path):
    n = 40
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("ring", "<u2")])
    rec["x"], rec["ring"] = np.arange(n), np.arange(n) % 16
    f = tmp_path / "vlp.pcd"
    _pcd(f, rec, "x y z ring", "4 4 4 2", "F F F U", n, 1)
    assert np.array_equal(read_pcd_rings(f)[1], np.arange(n) % 16)
    g = tmp_path / "plain.pcd"
    _pcd(g, np.ascontiguousarray(np.stack([rec["x"], rec["y"], rec["z"]], 1)), "x y z", "4 4 4", "F F F", n, 1)
    assert read_pcd_rings(g)[1] is None and "ring" not in open_input(str(g))[0].extra
