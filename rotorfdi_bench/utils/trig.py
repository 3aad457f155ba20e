"""Cosine and sine of many angles at once, by a table and the angle-addition formulas.

numpy evaluates float64 ``cos`` and ``sin`` element by element (about 15 ns each on a
CPU without AVX-512); the detectors need both of the rotation angle at every sample.
:func:`cos_sin` reduces every angle exactly to a table point a_j = j pi / 512 plus a
remainder b (abs(b) <= pi / 1024; a three-part Cody-Waite reduction, exact for
abs(angle) <= 2^21 rad = 2.1e6 rad, 37 min at 150 Hz; larger angles go to numpy), takes
cos a_j and sin a_j from a table (computed once in extended precision, rounded once)
and cos b, sin b from their Taylor polynomials (truncation error below 1e-18), then

    cos(a + b) = cos a + (cos a (cos b - 1) - sin a sin b),
    sin(a + b) = sin a + (sin a (cos b - 1) + cos a sin b).

No recurrence: every sample is computed from its own angle, so errors do not
accumulate and any block of samples gives the same values (bit for bit). The result
differs from ``numpy.cos`` / ``numpy.sin`` by at most a few units of 1e-16 (absolute;
both are within about one ulp of the exact value), and costs about a third.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cos_sin", "MAX_EXACT_ANGLE_RAD"]

_TABLE_BITS = 10
_M = 1 << _TABLE_BITS  # table points per revolution
_PI_HI = 3.141592653589793  # pi = _PI_HI + _PI_LO to about 107 bits
_PI_LO = 1.2246467991473532e-16
#: Largest abs(angle) (rad) reduced here: k = angle M / (2 pi) < 2^29, so k * _H1 is exact.
MAX_EXACT_ANGLE_RAD = float(2**21)

_STEP = 2.0 * _PI_HI / _M  # table spacing (rounded; only for the index)
_INV_STEP = _M / (2.0 * _PI_HI)
# 2 pi / M = _H1 + _H2 + _H3: _H1 has 24 significant bits (k * _H1 exact for k < 2^29),
# _H2 the next 29 bits of _PI_HI (exact), _H3 the part of pi below _PI_HI
_H1 = float(np.float32(_PI_HI)) * (2.0 / _M)
_H2 = (_PI_HI - float(np.float32(_PI_HI))) * (2.0 / _M)
_H3 = _PI_LO * (2.0 / _M)


def _table() -> tuple[np.ndarray, np.ndarray]:
    ld = np.longdouble
    pi = ld(_PI_HI) + ld(_PI_LO)
    a = np.arange(_M, dtype=ld) * (2 * pi / ld(_M))
    return np.cos(a).astype(float), np.sin(a).astype(float)


_COS, _SIN = _table()


def cos_sin(angle_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cos(angle), sin(angle))`` of a 1-D array of angles (rad), as new arrays.

    Equal to ``numpy.cos`` / ``numpy.sin`` to a few 1e-16 (absolute) for
    abs(angle) <= :data:`MAX_EXACT_ANGLE_RAD`; larger or non-finite angles fall back to
    numpy.

    Parameters
    ----------
    angle_rad : (n,) array_like
        Angles in rad.

    Returns
    -------
    cos, sin : (n,) ndarrays
    """
    phi = np.asarray(angle_rad, dtype=float)
    if phi.ndim != 1:
        raise ValueError(f"angle_rad must be 1-D, got shape {phi.shape}")
    if phi.size == 0 or not np.abs(phi).max() <= MAX_EXACT_ANGLE_RAD:  # also NaN, inf
        return np.cos(phi), np.sin(phi)
    k = np.multiply(phi, _INV_STEP)
    np.rint(k, out=k)  # the nearest table point (integer valued)
    j = k.astype(np.intp)
    np.bitwise_and(j, _M - 1, out=j)  # its index (two's complement: also for k < 0)
    b = k * _H1  # exact
    np.subtract(phi, b, out=b)  # exact (Sterbenz)
    t = k * _H2
    b -= t
    np.multiply(k, _H3, out=t)
    b -= t  # b = phi - k 2 pi / M, |b| <= pi / M
    b2 = np.multiply(b, b, out=k)
    # cos b - 1 = -b^2/2 + b^4/24 (next term b^6/720 < 2e-18), in t
    np.multiply(b2, 1.0 / 24.0, out=t)
    t -= 0.5
    t *= b2
    # sin b = b - b^3/6 + b^5/120 (next term < 1e-20), in b2
    b2 *= 1.0 / 120.0
    b2 -= 1.0 / 6.0
    b2 *= b * b
    b2 *= b
    b2 += b
    ca = _COS.take(j)
    sa = _SIN.take(j)
    cos = np.multiply(ca, t)
    np.multiply(sa, b2, out=b)
    cos -= b
    cos += ca
    sin = np.multiply(sa, t, out=t)
    np.multiply(ca, b2, out=b)
    sin += b
    sin += sa
    return cos, sin
