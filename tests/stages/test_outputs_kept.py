"""Issue 25: the speed steps keep the outputs. What the default pipeline makes of sample_data/
(every cluster's points, size, class, boxes and score) equals what was recorded in
tests/data/sample_outputs.json (scripts/build/record_outputs.py, delis.experiments.digest): the
labels and resampled points to the byte, the rest within 1e-4. A change meant to alter the
outputs records the file again."""

from __future__ import annotations

import json

from delis.experiments.digest import differences, digest

from conftest import REPO, SAMPLE


def test_sample_outputs_are_the_recorded_ones():
    want = json.loads((REPO / "tests" / "data" / "sample_outputs.json").read_text())
    got = digest(SAMPLE)
    assert want and differences(want, got) == []


def test_the_digest_sees_a_changed_output():
    want = json.loads((REPO / "tests" / "data" / "sample_outputs.json").read_text())
    frame = sorted(want)[0]
    moved = json.loads(json.dumps(want))
    moved[frame]["scores"][0] += 1e-3
    moved[frame]["classes"][0] = "Misc" if moved[frame]["classes"][0] != "Misc" else "Car"
    assert sorted(differences(want, moved)) == [f"{frame}: classes differs",
                                               f"{frame}: scores differs (largest difference 0.001)"]
