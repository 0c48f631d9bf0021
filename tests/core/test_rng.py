"""The counter-based noise: Box-Muller pairs, statistics, interpreted = compiled."""

from __future__ import annotations

import math

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.core.rng import mix64, standard_normal, stream_key

_G = 0x9E3779B97F4A7C15
_MASK = (1 << 64) - 1


def _mix(z: int) -> int:  # SplitMix64's finaliser in plain integers (an independent implementation)
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _pair(key: int, p: int) -> tuple[float, float]:
    h1 = _mix((key + (4 * p + 1) * _G) & _MASK)
    h2 = _mix((key + (4 * p + 2) * _G) & _MASK)
    u1 = ((h1 >> 11) + 1.0) * 2.0**-53
    u2 = (h2 >> 11) * 2.0**-53
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


def test_samples_are_the_two_outputs_of_box_muller_pairs() -> None:
    key = int(stream_key(7, "blk"))
    with np.errstate(over="ignore"):
        assert int(mix64(np.array([12345], dtype=np.uint64))[0]) == _mix(12345)
    idx = np.arange(40, dtype=np.uint64)
    z = standard_normal(np.uint64(key), idx)
    want = np.array([_pair(key, int(i) // 2)[int(i) % 2] for i in idx])
    np.testing.assert_allclose(z, want, rtol=0, atol=4e-15)  # numpy's SIMD sin/cos against libm: an ulp or two


def test_pairs_are_standard_normal_and_uncorrelated() -> None:
    z = standard_normal(stream_key(3, "stat"), np.arange(400_000, dtype=np.uint64))
    n = z.size
    assert abs(z.mean()) < 4.0 / math.sqrt(n)
    assert abs(z.var() - 1.0) < 4.0 * math.sqrt(2.0 / n)
    even, odd = z[0::2], z[1::2]
    assert abs(np.corrcoef(even, odd)[0, 1]) < 4.0 / math.sqrt(n / 2)  # the two outputs of a pair are independent
    assert abs(np.mean(odd**4) - 3.0) < 0.1  # Gaussian kurtosis for the sin outputs too


@pytest.mark.parametrize("shape", [(), 3, 4])
def test_compiled_noise_equals_interpreted(shape: int | tuple[int, ...]) -> None:
    d = sb.Diagram("noise_pairs", dt=1e-3)
    d.add("n", sb.WhiteNoise(std=2.0, mean=0.5, seed=11, shape=shape))
    a = d.simulate(0.2, mode="interpreted")["n"]
    b = d.simulate(0.2, mode="compiled")["n"]
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-14)
    flat = np.asarray(a).reshape(len(a), -1)
    key = int(stream_key(11, "n"))
    n_el = flat.shape[1]
    k = 57  # any tick: sample k * n_el + e
    want = [0.5 + 2.0 * _pair(key, (k * n_el + e) // 2)[(k * n_el + e) % 2] for e in range(n_el)]
    np.testing.assert_allclose(flat[k], want, rtol=0, atol=1e-14)
