"""features.band_limit: the kept band does not hinge on timing jitter in the measured rate."""

from __future__ import annotations

import numpy as np
import pytest

from tracksense.features.band_limit import band_terms, band_variance


@pytest.mark.parametrize(
    ("band_hz", "n", "fs", "k_want"), [(20.0, 1000, 100.0, 400), (2.5, 34, 20.0, 8)]
)
def test_k_is_stable_under_rate_jitter(band_hz, n, fs, k_want):
    # 2 B T an exact integer (20 Hz x 10 s) or a half (2.5 Hz x 1.7 s): a rate measured
    # from microsecond timestamps (1e-4 off) keeps the same terms, so the same statistics.
    x = np.random.default_rng(0).normal(size=(3, n))
    rates = fs * np.array([1 - 1e-4, 1.0, 1 + 1e-4])
    terms, k = band_terms(x, rates, band_hz)
    assert list(k) == [k_want] * 3
    var = band_variance(terms, k, n)
    assert np.isfinite(var).all() and (var < x.var(axis=-1)).all()


def test_band_at_nyquist_is_refused():
    x = np.random.default_rng(1).normal(size=(2, 200))
    _, k = band_terms(x, np.array([100.0, 100.05]), 50.0)
    assert list(k) == [-1, -1]


def test_band_just_below_nyquist_is_nan_with_the_reason_and_a_warning_line(tmp_path):
    """A band within BAND_EDGE_TOL below a stream's Nyquist frequency is dropped by
    band_terms (K = -1): the stream's warning line and each window's reason say so, as for
    a band above it."""
    from tracksense.config import load_vehicle_config
    from tracksense.features.band_limit import BAND_EDGE_TOL, band_reaches_nyquist
    from tracksense.features.windows import StreamingExtractor

    rate = 370.0  # within the 10 % rate tolerance: no rate line of its own
    band = 0.5 * rate * (1.0 - 0.5 * BAND_EDGE_TOL)  # 184.9075 Hz, 0.05 % below Nyquist
    assert band_reaches_nyquist(band, rate) and not band_reaches_nyquist(band, 1.01 * rate)
    _, k = band_terms(np.zeros((1, 3700)), np.array([rate]), band)
    assert list(k) == [-1]
    text = load_vehicle_config().toml_text
    assert "imu_statistics_hz = 80.0" in text
    toml = tmp_path / "near.toml"
    toml.write_text(text.replace("imu_statistics_hz = 80.0", f"imu_statistics_hz = {band!r}"))
    lines: list[str] = []
    ex = StreamingExtractor(load_vehicle_config(toml), source="near.mcap", on_warning=lines.append)
    rng = np.random.default_rng(2)
    ti, tm = np.arange(0.0, 25.0, 1 / rate), np.arange(0.0, 25.0, 1 / 100.0)
    rows = ex.push_imu(ti, *rng.normal(size=(6, ti.size))) + ex.push_motors(
        tm, *np.ones((4, tm.size))
    )
    rows += ex.flush()
    assert lines == [
        f"near.mcap: imu stream measured at 370.00 Hz: features.imu_statistics_hz = {band:g} Hz "
        "lies within 0.1 % below its 185 Hz Nyquist (taken as at it): the IMU *_std and "
        "yaw_rate_abs_mean are NaN"
    ]
    valid = [r for r in rows if r["valid"]]
    assert valid and all(np.isnan(r["ax_std"]) for r in valid)
    assert all("imu_std,yaw_rate_abs_mean:band_above_nyquist" in r["nan_reasons"] for r in valid)


def test_a_constant_window_has_exactly_zero_terms_and_one_that_only_looks_so_does_not():
    from tracksense.features.band_limit import band_terms, band_variance

    rng = np.random.default_rng(7)
    x = rng.normal(5.0, 1.0, (4, 400))
    x[1] = 5.25  # constant: no variation, exactly
    x[2, [0, 1, -1]] = 3.0  # its first, second and last samples equal, the rest varies
    x[3, :] = 1.0 / 3.0
    x[3, 200] = np.nextafter(1.0 / 3.0, 1.0)  # one sample off by one ulp
    terms, k = band_terms(x, np.full(4, 100.0), 20.0)
    var = band_variance(terms, k, 400)
    assert np.all(terms[1, 1:] == 0.0) and var[1] == 0.0
    assert var[2] > 0.2 and var[3] > 0.0 and var[0] > 0.2  # ~0.4: the band holds 40 % of the noise
    # each window's terms are those of the window alone
    for w in range(4):
        alone, _ = band_terms(x[w : w + 1], np.array([100.0]), 20.0)
        np.testing.assert_array_equal(alone[0], terms[w])
