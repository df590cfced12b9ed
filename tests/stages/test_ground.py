"""The sector ground's compiled sums and heights against numpy, step by step."""

import numpy as np
import pytest

from delis.ground import GroundConfig, ground_mask
from delis.io.readers import open_input
from delis.native.reference import sector_ground as _sector_planes_reference

from conftest import synthetic_scan


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sector_ground_equals_the_numpy_reference_on_synthetic_scans(seed):
    p = synthetic_scan(seed)
    for cfg in (GroundConfig(), GroundConfig(n_lowest=1, n_sectors=7, n_rings=3), GroundConfig(n_lowest=40)):
        got = ground_mask(p, cfg)
        assert got.dtype == bool and got.shape == (len(p),)
        assert np.array_equal(got, _sector_planes_reference(p, cfg))
        # float64 and strided points take numpy's copies of the columns: the same mask
        assert np.array_equal(ground_mask(p.astype(np.float64), cfg), got)
        assert np.array_equal(ground_mask(p[:, :3], cfg), got)


@pytest.mark.slow
@pytest.mark.realdata
def test_sector_ground_equals_the_numpy_reference_on_real_scans(object_root, sequence):
    n = 0
    for root in (object_root, sequence):
        for scan in open_input(str(root)):
            got = ground_mask(scan.points)
            assert np.array_equal(got, _sector_planes_reference(scan.points, GroundConfig()))
            # a real scan is largely road, never all of it: an open square (object frame 000012)
            # is 82% ground, a street lined with cars and walls about 40%
            assert 0.2 < got.mean() < 0.9, scan.path
            n += 1
    assert n >= 3


def test_ground_kernels_refuse_bins_out_of_range():
    from delis import _native

    x = np.zeros(3, np.float32)
    with pytest.raises(ValueError, match="outside"):
        _native.ground_seed_sums(x, x, x, np.array([0, 1, 9]), 4, 10, 0.2, np.empty((4, 9)))
