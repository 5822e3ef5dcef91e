"""Band-limited white noise with Simulink's semantics: held Gaussian samples of variance
power / sample_time, seeded."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_src.exceptions import ParameterError
from fmu_src.noise import BandLimitedWhiteNoise, noise_power, noise_std


def test_power_and_std_are_inverse():
    """sigma = sqrt(P / t_s) and P = sigma^2 t_s undo each other (0.1 V at 10 ms: 1e-4 V^2 s)."""
    assert noise_power(0.1, 0.01) == pytest.approx(1e-4, rel=1e-15)
    assert noise_std(1e-4, 0.01) == pytest.approx(0.1, rel=1e-15)
    for std, ts in ((0.5, 0.002), (2.4, 0.01), (1e-3, 1.0)):
        assert noise_std(noise_power(std, ts), ts) == pytest.approx(std, rel=1e-14)
    for power, ts in ((1e-3, 0.002), (0.3, 0.05)):
        assert noise_power(noise_std(power, ts), ts) == pytest.approx(power, rel=1e-14)


def test_statistics_of_the_samples():
    """Over 200,000 samples per channel the mean is 0 and the standard deviation is the
    requested one within 1 %; channels are uncorrelated."""
    noise = BandLimitedWhiteNoise([0.5, 2.0], sample_time=0.001, seed=7, duration=200.0)
    samples = noise.samples
    assert samples.shape == (200001, 2)
    assert samples.std(axis=0) == pytest.approx([0.5, 2.0], rel=0.01)
    assert np.abs(samples.mean(axis=0)).max() < 5 * 2.0 / math.sqrt(len(samples))
    corr = np.corrcoef(samples.T)[0, 1]
    assert abs(corr) < 0.01
    # Successive samples are independent (white): lag-1 autocorrelation about 0.
    x = samples[:, 0]
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 0.01


def test_values_are_held_over_the_sample_time():
    """Queried on a finer grid, the value changes only at multiples of sample_time."""
    noise = BandLimitedWhiteNoise([1.0], sample_time=0.01, seed=3, duration=1.0)
    t = np.arange(0, 1.0, 0.002)                     # 5 queries per sample
    values = noise.at_times(t)[:, 0]
    for i in range(0, len(t), 5):
        assert np.all(values[i:i + 5] == values[i])
        assert values[i] == noise.samples[i // 5, 0]
    assert np.count_nonzero(np.diff(values)) == len(t) // 5 - 1
    # Queries past the end hold the last sample.
    assert noise.at_times(np.array([5.0]))[0, 0] == noise.samples[-1, 0]


def test_seeded_reproducible_and_seed_dependent():
    """Same seed, same sequence; another seed, another sequence (same statistics)."""
    a = BandLimitedWhiteNoise([1.0, 1.0], 0.002, seed=42, duration=10.0).samples
    b = BandLimitedWhiteNoise([1.0, 1.0], 0.002, seed=42, duration=10.0).samples
    c = BandLimitedWhiteNoise([1.0, 1.0], 0.002, seed=43, duration=10.0).samples
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert abs(np.corrcoef(a[:, 0], c[:, 0])[0, 1]) < 0.05


def test_scaling_is_per_channel_and_zero_std_is_silent():
    """Channel std scales the same standard normal draw; std 0 gives zeros."""
    a = BandLimitedWhiteNoise([1.0, 0.0], 0.01, seed=5, duration=2.0).samples
    b = BandLimitedWhiteNoise([3.0, 0.0], 0.01, seed=5, duration=2.0).samples
    assert np.allclose(b[:, 0], 3.0 * a[:, 0], rtol=1e-15, atol=0)
    assert np.all(a[:, 1] == 0.0)


@pytest.mark.parametrize("std, ts", [([1.0], 0.0), ([1.0], math.nan), ([-1.0], 0.01), ([math.inf], 0.01)])
def test_invalid_noise_raises(std, ts):
    """Non-positive sample time or negative/non-finite std is a ParameterError."""
    with pytest.raises(ParameterError):
        BandLimitedWhiteNoise(std, ts, seed=0, duration=1.0)
