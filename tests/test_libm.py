"""``deform_env.libm.sincos`` gives the floats of numba's own ``np.sin`` and ``np.cos``, bit for bit."""

from __future__ import annotations

import platform

import numba as nb
import numpy as np
import pytest

from deform_env.libm import HAVE_SINCOS, sincos


@nb.njit(cache=False)
def _joint(a):  # pragma: no cover - compiled
    out = np.empty((a.shape[0], 2))
    for i in range(a.shape[0]):
        out[i, 0], out[i, 1] = sincos(a[i])
    return out


@nb.njit(cache=False)
def _separate(a):  # pragma: no cover - compiled
    out = np.empty((a.shape[0], 2))
    for i in range(a.shape[0]):
        out[i, 0], out[i, 1] = np.sin(a[i]), np.cos(a[i])
    return out


def _bits(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x).view(np.int64)


def test_glibc_has_sincos():
    """On the GNU C library the single call is the one taken (else the fast path is never tested)."""
    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not the GNU C library")
    assert HAVE_SINCOS


@pytest.mark.parametrize("scale", [1e-8, 1e-3, 1.0, np.pi, 7.0, 1e3, 1e6, 1e12, 1e300])
def test_sincos_bit_for_bit(scale):
    a = np.random.default_rng(int(np.log10(scale) + 400)).uniform(-scale, scale, 200_000)
    np.testing.assert_array_equal(_bits(_joint(a)), _bits(_separate(a)))


def test_sincos_special_values():
    k = np.arange(-64, 65)
    a = np.concatenate([
        [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308],
        k * (np.pi / 4), k * (np.pi / 2), np.nextafter(k * (np.pi / 4), np.inf), np.nextafter(k * (np.pi / 4), -np.inf),
        2.0 ** np.arange(-60, 1024, 7), -(2.0 ** np.arange(-60, 1024, 7)),
    ])
    np.testing.assert_array_equal(_bits(_joint(a)), _bits(_separate(a)))
