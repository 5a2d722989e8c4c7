"""The one spread and the one test the reports use."""

import statistics

import pytest
from hypothesis import given
from hypothesis import strategies as st

from experiments.report.stats import SPREAD, plus_minus, sample_std

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(st.lists(finite, min_size=2, max_size=30))
def test_sample_std_is_the_ddof_1_estimate(values):
    assert sample_std(values) == pytest.approx(statistics.stdev(values), rel=1e-9, abs=1e-6)


@given(st.lists(finite, max_size=1))
def test_fewer_than_two_values_have_no_spread(values):
    assert sample_std(values) is None


def test_the_declared_spread_and_its_formatting():
    assert "ddof 1" in SPREAD
    assert plus_minus(5.4, sample_std([4.0, 6.0])) == "5.40 +- 1.41"
    assert plus_minus(17261.4, None, digits=0) == "17261"
