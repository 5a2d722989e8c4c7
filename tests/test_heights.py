"""The one height-map encoding (sim.heights): millimetre integers in both directions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sim.heights import HEIGHT_UNIT_M, HeightmapRangeError, max_storable_height, to_metres, to_millimetres


def test_heightmaps_in_millimetres_become_metres() -> None:
    mm = np.array([[[0, 20], [40, 60]]], dtype=np.uint16)
    assert np.allclose(to_metres(mm), [[[0, 0.02], [0.04, 0.06]]])
    assert np.allclose(to_metres(mm.astype(np.uint8)), to_metres(mm))
    assert to_metres(mm.astype(np.float32) / 1000).dtype == np.float32
    with pytest.raises(HeightmapRangeError, match="bool"):
        to_metres(np.zeros((1, 2, 2), dtype=bool))


@settings(max_examples=50, deadline=None)
@given(arrays(np.float32, (3, 4), elements=st.floats(-0.001953125, 0.25, width=32)),
       st.sampled_from([np.uint8, np.uint16]))
def test_encoding_round_trips_within_half_a_millimetre(heights: np.ndarray, dtype: type) -> None:
    mm = to_millimetres(heights, dtype)
    assert mm.dtype == dtype
    back = to_metres(mm)
    assert np.all(np.abs(back - np.clip(heights, 0, None)) <= 0.5 * HEIGHT_UNIT_M + 1e-6)
    assert np.array_equal(to_millimetres(back, dtype), mm)  # decoding then encoding is exact


def test_too_tall_or_not_finite_is_refused_naming_the_value() -> None:
    assert max_storable_height(np.uint8) == pytest.approx(0.255)
    with pytest.raises(HeightmapRangeError, match="0.3000"):
        to_millimetres(np.full((2, 2), 0.3, np.float32), np.uint8)
    assert to_millimetres(np.full((2, 2), 0.3, np.float32), np.uint16).max() == 300
    with pytest.raises(HeightmapRangeError, match="NaN"):
        to_millimetres(np.full((2, 2), np.nan, np.float32))
