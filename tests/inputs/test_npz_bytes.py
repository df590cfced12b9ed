"""The npz writer (delis.io.writers.save_npz) assembles the archive itself, in one pass; its bytes
must be the zipfile module's (save_npz_zipfile), member for member, for every array a scan's
output holds and for the odd ones that take the zipfile path."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from delis.io.writers import save_npz, save_npz_zipfile
from delis.pipeline import PipelineConfig, segment_scan

from conftest import SAMPLE


def both(arrays: dict, prefix: bytes = b"") -> tuple[bytes, bytes]:
    out = []
    for write in (save_npz, save_npz_zipfile):
        f = io.BytesIO()
        f.write(prefix)
        write(f, arrays)
        out.append(f.getvalue())
    return out[0], out[1]


def odd_arrays() -> dict:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 7)).astype(np.float32)
    return {
        "scalar": np.float64(3.5),
        "zero_d": np.array(7, np.int64),
        "empty": np.zeros((0, 3), np.float32),
        "empty_labels": np.zeros(0, np.int32),
        "flags": rng.random(11) > 0.5,
        "names": np.array(["Car", "Pedestrian", "Cyclist", "Misc"]),
        "big_endian": np.arange(6, dtype=">i4").reshape(2, 3),
        "fortran": np.asfortranarray(a),             # the zipfile path: fortran_order in the header
        "strided": a[:, ::2],                         # the zipfile path: not contiguous
        "fields": np.zeros(3, [("x", "f4"), ("n", "i2")]),  # the zipfile path: a structured dtype
        "int_list": [1, 2, 3],                        # not an array: np.asanyarray makes it one
        "points": rng.normal(size=(1000, 3)).astype(np.float32),
    }


def test_odd_arrays_give_zipfiles_bytes(monkeypatch):
    arrays = odd_arrays()
    ours, ref = both(arrays)
    assert ours == ref
    with np.load(io.BytesIO(ours), allow_pickle=False) as z:
        assert list(z.files) == list(arrays)
        for k, v in arrays.items():
            np.testing.assert_array_equal(z[k], np.asanyarray(v))
    # each plain array alone (the fast path throughout), and none at all
    for k in ("scalar", "zero_d", "empty", "flags", "names", "big_endian", "int_list", "points"):
        assert assembled({k: arrays[k]}, monkeypatch) == both({k: arrays[k]})[1], k
    assert assembled({}, monkeypatch) == both({})[1]


def test_an_archive_that_does_not_start_the_file():
    """zipfile's offsets are the file's: an archive written after other bytes says so alike."""
    arrays = {"a": np.arange(10), "b": np.ones((2, 2), np.float32)}
    ours, ref = both(arrays, prefix=b"x" * 37)
    assert ours == ref
    assert zipfile.ZipFile(io.BytesIO(ours)).testzip() is None


def test_object_arrays_are_refused_as_before():
    with pytest.raises(ValueError, match="allow_pickle"):
        save_npz(io.BytesIO(), {"o": np.array([{}, None], dtype=object)})


def assembled(arrays: dict, monkeypatch) -> bytes:
    """save_npz's bytes, with the zipfile path shut, so that they are surely its own."""
    import delis.io.writers as w

    def shut(f, arrays):
        raise AssertionError("save_npz took the zipfile path")

    with monkeypatch.context() as m:
        m.setattr(w, "save_npz_zipfile", shut)
        f = io.BytesIO()
        save_npz(f, arrays)
    return f.getvalue()


def test_a_scans_output_gives_zipfiles_bytes(monkeypatch):
    from delis.classify.classifier import Classifier
    from delis.io.readers import open_input
    from delis.pipeline import classify_segments

    ds = open_input(str(SAMPLE))
    clf = Classifier(None, threads=1)
    for i in range(min(2, len(ds))):
        segs = classify_segments(segment_scan(ds[i], PipelineConfig()), clf)
        arrays = segs.to_arrays()
        ours, ref = assembled(arrays, monkeypatch), both(arrays)[1]
        assert ours == ref
        assert zipfile.ZipFile(io.BytesIO(ours)).testzip() is None
