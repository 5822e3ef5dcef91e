"""The metrics' Butterworth filters (cosim/report/filters.py) against hand-computed gains and
against scipy.signal, the independent implementation they replace at import time."""
import math

import numpy as np
import pytest
import scipy.signal as ss

from cosim.report import filters
from cosim.report.filters import SectionFilter, butterworth, gain_at, steady_state

CASES = [(4, 10.0, 500.0), (2, 3.0, 100.0), (4, (0.2, 5.0), 500.0), (4, (0.2, 5.0), 1000.0),
         (6, (1.0, 40.0), 1000.0), (4, (0.2, 5.0), 12.5)]


@pytest.mark.parametrize("order, band, fs", CASES)
def test_design_is_scipys(order, band, fs):
    kind = "highpass" if np.ndim(band) == 0 else "bandpass"
    expected = ss.butter(order, band, kind, fs=fs, output="sos")
    np.testing.assert_allclose(butterworth(order, band, fs), expected, rtol=0, atol=1e-14)
    # scipy solves a linear system for the initial state; the closed form agrees to its rounding
    np.testing.assert_allclose(steady_state(butterworth(order, band, fs)), ss.sosfilt_zi(expected),
                               rtol=0, atol=1e-10)
    for frequency in (0.1, 1.0, 3.0, 0.45 * fs):
        assert gain_at(butterworth(order, band, fs), frequency, fs) == pytest.approx(
            abs(ss.sosfreqz(expected, worN=[frequency], fs=fs)[1][0]), rel=1e-9, abs=1e-12)


def test_gains_by_hand():
    """A Butterworth filter is -3 dB at its edges (the pre-warping puts them there), 0 at DC
    for both, 1 at Nyquist for a high-pass, 1 at the band's geometric centre after warping."""
    fs = 500.0
    high = butterworth(4, 10.0, fs)
    assert gain_at(high, 10.0, fs) == pytest.approx(1 / math.sqrt(2), abs=1e-12)
    assert gain_at(high, 1e-9, fs) == pytest.approx(0.0, abs=1e-12)
    assert gain_at(high, fs / 2, fs) == pytest.approx(1.0, abs=1e-12)
    band = butterworth(4, (0.2, 5.0), fs)
    for edge in (0.2, 5.0):
        assert gain_at(band, edge, fs) == pytest.approx(1 / math.sqrt(2), abs=1e-9)
    # the analog centre sqrt(w1 w2) of the warped edges, mapped back to Hz
    w1, w2 = (2 * fs * math.tan(math.pi * f / fs) for f in (0.2, 5.0))
    centre = fs / math.pi * math.atan(math.sqrt(w1 * w2) / (2 * fs))
    assert gain_at(band, centre, fs) == pytest.approx(1.0, abs=1e-9)
    # at rest on a constant: a high-pass's output is 0 from the first sample
    np.testing.assert_allclose(SectionFilter(high)(np.full(50, 3.0)), 0.0, atol=1e-12)


@pytest.mark.parametrize("order, band, fs", CASES)
def test_filtering_in_chunks_is_scipys_bit_for_bit(order, band, fs):
    sections = butterworth(order, band, fs)
    x = np.random.default_rng(7).normal(size=2000) + 0.5
    zi = steady_state(sections) * x[0]
    expected, _ = ss.sosfilt(sections, x, zi=zi)
    f = SectionFilter(sections)
    got = np.concatenate([f(x[:1]), f(x[1:250]), f(x[250:1999]), f(x[1999:])])
    if filters._load_kernel() is None:
        pytest.skip("no C compiler: the filter is scipy's sosfilt itself")
    np.testing.assert_array_equal(got, expected)


def test_without_the_kernel_scipy_filters(monkeypatch):
    sections = butterworth(4, 10.0, 500.0)
    x = np.random.default_rng(3).normal(size=700)
    native = SectionFilter(sections)
    expected = np.concatenate([native(x[:300]), native(x[300:])])
    monkeypatch.setattr(filters, "_load_kernel", lambda: None)
    fallback = SectionFilter(sections)
    np.testing.assert_array_equal(np.concatenate([fallback(x[:300]), fallback(x[300:])]), expected)


@pytest.mark.parametrize("order, band", [(3, 10.0), (0, 10.0), (4, 300.0), (4, -1.0),
                                         (4, (5.0, 0.2)), (4, (0.2, 5.0, 7.0))])
def test_bad_designs_are_refused(order, band):
    with pytest.raises(ValueError):
        butterworth(order, band, 500.0)
