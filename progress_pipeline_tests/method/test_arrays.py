"""Column-wise minima and maxima: the same bits as numpy's axis-0 reductions."""

import numpy as np
import pytest

from progress_pipeline.method.arrays import column_max, column_min


@pytest.mark.parametrize(
    "array",
    [
        np.random.default_rng(1).normal(size=(10_001, 3)) * 1e6,
        np.random.default_rng(2).integers(-(2**40), 2**40, size=(5_000, 3)),
        np.random.default_rng(3).normal(size=(777, 2)).astype(np.float32),
        np.array([[1.0, np.nan, 3.0], [0.0, 2.0, -np.inf]]),
        np.array([[-0.0, 0.0, 5.0]]),
    ],
    ids=["float64 georeferenced", "int64 voxel keys", "float32 plan", "nan and inf", "one row"],
)
def test_column_min_and_max_are_numpys_axis_0_reductions_to_the_bit(array):
    for ours, numpys in ((column_min(array), array.min(axis=0)), (column_max(array), array.max(axis=0))):
        assert ours.dtype == numpys.dtype and ours.shape == numpys.shape
        assert ours.tobytes() == numpys.tobytes()


def test_column_min_of_no_rows_fails_as_numpy_does():
    with pytest.raises(ValueError):
        column_min(np.zeros((0, 3)))
