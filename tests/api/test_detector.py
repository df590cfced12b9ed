"""The Detector owns its backend choice and its pickling (what the batch commands and Ray rely on)."""

import os
import pickle

import numpy as np
import pytest
from conftest import synthetic_scan, tiny_checkpoint

import delis


def test_the_detector_says_its_backend_before_loading_the_model(tmp_path):
    bundled = delis.Detector()
    assert bundled.backend == "numpy" and bundled._classifier is None
    assert bundled.load().classifier.backend == "numpy"
    own = delis.Detector(tiny_checkpoint(tmp_path / "tiny.pt"))
    assert own.backend == "torch" and own._classifier is None


@pytest.mark.slow
def test_a_pickled_detector_brings_its_model_and_loads_its_own(tmp_path):
    path = tiny_checkpoint(tmp_path / "tiny.pt")
    det = delis.Detector(path, shape_model=False).load()
    scan = synthetic_scan()
    want = det.detect(scan)
    blob = pickle.dumps(det)
    assert det._classifier is not None and det.threads is None   # the original is left as it was
    os.unlink(path)                                              # a worker elsewhere cannot see the path
    copy = pickle.loads(blob)
    assert copy._classifier is None and copy.model == path
    got = copy.detect(scan)
    assert copy.classifier.backend == "torch"
    for k in ("class_ids", "scores", "class_scores", "boxes"):
        assert np.array_equal(getattr(got, k), getattr(want, k)), k


def test_the_run_command_does_not_touch_the_detector():
    from delis.batch import ClassifyTask, RunTask

    det = delis.Detector()
    before = dict(det.__dict__)
    task = RunTask(det)
    pickle.loads(pickle.dumps(task))
    assert det.__dict__ == before and isinstance(task, ClassifyTask)
