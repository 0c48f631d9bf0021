"""Counter-based Gaussian noise: a pure function of (seed, stream, sample).

No generator state to carry, snapshot or restore: the value of sample i of a
stream is computed directly, so noise is identical whether a run is chunked,
batched, resumed from a snapshot or executed by generated C code (the same
SplitMix64 + Box-Muller arithmetic is emitted in C by the code generator).

Samples come in pairs: samples ``2p`` and ``2p + 1`` are the two outputs
``r cos(theta)`` and ``r sin(theta)`` of one Box-Muller transform, so a
consumer that needs both (consecutive noise channels of one tick) pays one
pair of hashes, one ``log`` and one ``sincos`` for two samples. The even
samples equal those of the earlier one-output-per-pair scheme.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_TWO53 = 2.0**-53


def mix64(z: ArrayLike) -> NDArray[np.uint64]:
    """SplitMix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    bits = np.asarray(z, dtype=np.uint64)
    bits = (bits ^ (bits >> np.uint64(30))) * _M1
    bits = (bits ^ (bits >> np.uint64(27))) * _M2
    return bits ^ (bits >> np.uint64(31))


def fnv1a64(text: str) -> int:
    """Stable 64-bit FNV-1a hash of a string (Python's hash() is salted per process)."""
    h = 0xCBF29CE484222325
    for byte in text.encode("utf-8"):
        h ^= byte
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def stream_key(seed: np.ndarray | int, stream: str) -> np.ndarray:
    """Key of the noise stream ``stream`` (a block path) for integer ``seed`` (may be an array)."""
    s = np.asarray(seed, dtype=np.float64)
    if np.any(s < 0) or np.any(s != np.floor(s)) or np.any(s >= 2.0**53):
        raise ValueError("seed must be a whole number in [0, 2**53)")
    with np.errstate(over="ignore"):
        return mix64(s.astype(np.uint64) ^ mix64(np.uint64(fnv1a64(stream))))


def standard_normal(key: np.ndarray, index: np.ndarray) -> np.ndarray:
    """N(0, 1) samples number ``index`` (uint64-able) of the streams with ``key``; broadcasts.

    Sample ``index`` is output ``index % 2`` (cos, sin) of the Box-Muller pair ``index // 2``,
    whose uniforms hash the counters ``4 p + 1`` and ``4 p + 2`` (as the C helper ``sb_normal_pair``).
    """
    idx = np.asarray(index, dtype=np.uint64)
    with np.errstate(over="ignore"):
        i = (idx >> np.uint64(1)) * np.uint64(4)
        k = np.asarray(key, dtype=np.uint64)
        h1 = mix64(k + (i + np.uint64(1)) * _GOLDEN)
        h2 = mix64(k + (i + np.uint64(2)) * _GOLDEN)
    u1 = ((h1 >> np.uint64(11)).astype(np.float64) + 1.0) * _TWO53  # (0, 1]
    u2 = (h2 >> np.uint64(11)).astype(np.float64) * _TWO53  # [0, 1)
    r = np.sqrt(-2.0 * np.log(u1))
    theta = 2.0 * np.pi * u2
    odd = np.broadcast_to((idx & np.uint64(1)).astype(bool), r.shape)
    if not odd.any():
        return r * np.cos(theta)
    return np.where(odd, r * np.sin(theta), r * np.cos(theta))
