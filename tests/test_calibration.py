"""Temperature scaling (Guo et al. 2017): it must lower held-out NLL of a miscalibrated model."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from abstraction.classifiers.calibration import (
    CalibrationError,
    TemperatureScaler,
    expected_calibration_error,
    fit_temperature,
    nll,
    softmax,
)


def calibrated_data(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Logits and labels drawn from softmax(logits): perfectly calibrated at T = 1."""
    z = rng.normal(0.0, 1.5, size=(n, k))
    p = softmax(z)
    u = rng.random(n)[:, None]
    y = (np.cumsum(p, axis=1) < u).sum(axis=1).clip(0, k - 1)
    return z, y


@pytest.mark.parametrize("scale", [4.0, 0.3])
def test_recovers_the_temperature_of_scaled_logits(scale: float) -> None:
    rng = np.random.default_rng(0)
    z, y = calibrated_data(rng, 6000, 5)
    t = fit_temperature(scale * z, y)
    assert t == pytest.approx(scale, rel=0.15)


def test_lowers_heldout_nll_and_ece_of_an_overconfident_model() -> None:
    rng = np.random.default_rng(1)
    z, y = calibrated_data(rng, 4000, 4)
    over = 5.0 * z  # over-confident: same ranking, far too peaked
    fit, test = slice(0, 2000), slice(2000, None)
    scaler = TemperatureScaler().fit(over[fit], y[fit])
    assert scaler.temperature > 2.0
    assert nll(over[test], y[test], scaler.temperature) < 0.8 * nll(over[test], y[test])
    ece_before = expected_calibration_error(softmax(over[test]), y[test])
    ece_after = expected_calibration_error(scaler.transform(over[test]), y[test])
    assert ece_after < 0.5 * ece_before
    # scaling never changes the predicted class
    assert np.array_equal(scaler.transform(over[test]).argmax(1), over[test].argmax(1))


def test_lowers_heldout_nll_of_an_overfitted_torch_model() -> None:
    """A real miscalibrated model: logistic regression overfitted to noisy labels."""
    torch.manual_seed(0)
    rng = np.random.default_rng(2)
    n, d, k = 1200, 40, 3
    x = rng.normal(size=(n, d)).astype(np.float32)
    w = rng.normal(size=(d, k)).astype(np.float32)
    y = (x @ w).argmax(1)
    flip = rng.random(n) < 0.3
    y[flip] = rng.integers(0, k, flip.sum())
    train, held, test = slice(0, 200), slice(200, 700), slice(700, None)
    model = torch.nn.Linear(d, k)
    opt = torch.optim.Adam(model.parameters(), lr=0.05)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    for _ in range(300):  # no weight decay, long training: memorises the noise, over-confident
        loss = torch.nn.functional.cross_entropy(model(xt[train]), yt[train])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        z = model(xt).numpy().astype(np.float64)
    t = fit_temperature(z[held], y[held])
    assert t > 1.5  # over-confident model: softened
    assert nll(z[test], y[test], t) < nll(z[test], y[test]) - 0.2


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 60), k=st.integers(2, 6),
       scale=st.floats(0.01, 30.0))
def test_fitted_temperature_is_never_worse_than_one_on_its_fit_set(seed, n, k, scale) -> None:
    rng = np.random.default_rng(seed)
    z = scale * rng.normal(size=(n, k))
    y = rng.integers(0, k, n)
    t = fit_temperature(z, y)
    assert t > 0
    assert nll(z, y, t) <= nll(z, y, 1.0) + 1e-9


def test_degenerate_inputs_give_temperature_one() -> None:
    assert fit_temperature(np.zeros((0, 3)), np.zeros(0, dtype=np.int64)) == 1.0
    assert fit_temperature(np.zeros((5, 1)), np.zeros(5, dtype=np.int64)) == 1.0


def test_bad_inputs_are_rejected_with_the_offending_value() -> None:
    with pytest.raises(CalibrationError, match="outside"):
        fit_temperature(np.zeros((3, 2)), np.array([0, 1, 2]))
    with pytest.raises(CalibrationError, match=r"\(N, K\)"):
        nll(np.zeros(3), np.zeros(3, dtype=np.int64))
    with pytest.raises(CalibrationError, match="integers"):
        nll(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(CalibrationError, match="NaN"):
        fit_temperature(np.full((2, 2), np.nan), np.array([0, 1]))
    with pytest.raises(CalibrationError, match="-1.0"):
        TemperatureScaler(-1.0)
    with pytest.raises(CalibrationError, match="positive"):
        softmax(np.zeros((2, 2)), temperature=0.0)
