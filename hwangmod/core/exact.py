"""Arithmetic that gives the same bits on every machine: what scene sampling and label geometry use.

numpy hands matrix products to OpenBLAS, whose kernel (and so its summation order and fused multiply-adds)
is chosen by the CPU it runs on; numpy's own ``sin``/``exp``/``arctan2``/``power`` switch to other
implementations on AVX-512 machines; glibc's ``sin``/``cos``/``pow`` have FMA variants picked at load time.
Each gives results a last bit apart, and a scene written with full float precision then differs from
machine to machine (and an accept/reject test can flip). Everything here is built only from IEEE
operations that are correctly rounded on any machine (``+ - * /``, ``sqrt``, ``rint``, ``ldexp``,
``frexp``), each a separate numpy call (so nothing is fused), with products summed in a fixed order:

* :func:`mm`, :func:`dot`, :func:`norm`, :func:`cross` — matrix products, dot products and lengths;
* :func:`sin`, :func:`cos`, :func:`arctan2`, :func:`arcsin`, :func:`arccos`, :func:`exp`, :func:`log`,
  :func:`power` — fdlibm's reductions and polynomials (within ~2 ulp of the correctly rounded value).

Inputs may be Python scalars or arrays; scalars come back as Python floats. The domains are those the
sampler uses: angles up to ~1e5 rad, finite arguments (no inf/nan handling beyond what falls out).

Scalars and short vectors take a fast path (:func:`_sincos1`, :func:`dot` / :func:`norm` of 1-D vectors)
that does the same IEEE operations, in the same order, on Python floats: the same bits as the array path
(tests/test_exact.py checks it on many random inputs), at a few microseconds a call instead of ~100.
"""

from __future__ import annotations

import math

import numpy as np


def _arr(x):
    return np.asarray(x, dtype=float)


def _out(r, *inputs):
    return float(r) if all(np.ndim(x) == 0 for x in inputs) else r


# ------------------------------------------------------------------ products, in a fixed order
def mm(a, b) -> np.ndarray:
    """``a @ b`` with numpy's broadcasting rules for 1-D and stacked operands, summed k = 0, 1, ... in order."""
    a, b = _arr(a), _arr(b)
    if a.ndim == 1 and b.ndim == 1:
        return dot(a, b)
    if b.ndim == 1:  # (..., n, k) @ (k,) -> (..., n)
        n, term = b.shape[0], lambda k: (a[..., k], b[k])
    elif a.ndim == 1:  # (k,) @ (..., k, m) -> (..., m)
        n, term = a.shape[0], lambda k: (a[k], b[..., k, :])
    else:
        if a.shape[-1] != b.shape[-2]:
            raise ValueError(f"mm: shapes {a.shape} and {b.shape} do not align")
        n, term = a.shape[-1], lambda k: (a[..., :, k, None], b[..., None, k, :])
    s = np.multiply(*term(0))
    tmp = np.empty_like(s)
    for k in range(1, n):  # one rounded product, then one rounded sum, per k: the same bits everywhere
        np.multiply(*term(k), out=tmp)
        s += tmp
    return s


def dot(a, b, axis: int = -1):
    """Sum of ``a * b`` along ``axis``, in index order."""
    p = _arr(a) * _arr(b)
    if p.ndim == 1:  # one vector: the same products and sums on Python floats
        p = p.tolist()
        s = p[0]
        for t in p[1:]:
            s += t
        return s
    p = np.moveaxis(p, axis, 0)
    s = p[0].copy()
    for t in p[1:]:
        s += t
    return _out(s, s)


def norm(x, axis: int | None = None, keepdims: bool = False):
    """Euclidean length: of the whole vector (``axis=None``, 1-D input) or along ``axis``."""
    x = _arr(x)
    if axis is None:
        x, axis = x.reshape(-1), 0
    if x.ndim == 1:  # math.sqrt is correctly rounded, as np.sqrt is
        r = np.float64(math.sqrt(dot(x, x)))
        return np.array([r]) if keepdims else r
    r = np.sqrt(dot(x, x, axis=axis))
    return np.expand_dims(r, axis) if keepdims else r


def cross(a, b) -> np.ndarray:
    """Cross product of 3-vectors along the last axis (each component one product difference)."""
    a, b = _arr(a), _arr(b)
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _poly(x, coeffs):
    """Horner's rule, highest coefficient last in ``coeffs`` reversed: c0 + x (c1 + x (c2 + ...)); ``x`` an
    array or a Python float."""
    r = coeffs[-1] if isinstance(x, float) else np.full_like(x, coeffs[-1])
    for c in coeffs[-2::-1]:
        r = r * x
        r = r + c
    return r


# ------------------------------------------------------------------ sin, cos (fdlibm kernels)
_PIO2_1, _PIO2_1T = 1.57079632673412561417e00, 6.07710050650619224932e-11  # pi/2 = 1 + 1t; 33 bits in _1
_PIO2_2, _PIO2_2T = 6.07710050630396597660e-11, 2.02226624879595063154e-21
_PIO2_3, _PIO2_3T = 2.02226624871116645580e-21, 8.47842766036889956997e-32
_INVPIO2 = 6.36619772367581382433e-01
_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
      2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
      -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)


def _reduce(x):
    """x = n pi/2 + (y0 + y1), |y0 + y1| <= pi/4 (Cody-Waite in three parts; exact for |n| < 2**20)."""
    n = np.rint(x * _INVPIO2)
    y0, y1 = _cody_waite(x, n)
    return n.astype(np.int64) & 3, y0, y1


def _cody_waite(x, n):
    """(y0, y1) = x - n pi/2 in two parts, for arrays or Python floats alike (fdlibm's medium-size branch,
    always taken, with pi/2 in three parts)."""
    r = x - n * _PIO2_1
    t = r
    w = n * _PIO2_2
    r = t - w
    w = n * _PIO2_2T - ((t - r) - w)
    t = r
    w = n * _PIO2_3
    r = t - w
    w = n * _PIO2_3T - ((t - r) - w)
    y0 = r - w
    return y0, (r - y0) - w


def _ksin(x, y):
    z = x * x
    v = z * x
    r = _poly(z, _S[1:])
    return x - ((z * (0.5 * y - v * r) - y) - v * _S[0])


def _kcos(x, y):
    z = x * x
    r = z * _poly(z, _C)
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


def _sincos(x):
    q, y0, y1 = _reduce(x)
    s, c = _ksin(y0, y1), _kcos(y0, y1)
    sin = np.select([q == 0, q == 1, q == 2], [s, c, -s], -c)
    cos = np.select([q == 0, q == 1, q == 2], [c, -s, -c], s)
    return sin, cos


def _sincos1(x: float) -> tuple[float, float]:
    """:func:`_sincos` of one finite Python float: the same operations in the same order (``round`` rounds
    half to even as ``np.rint`` does; a zero keeps the sign ``np.rint`` gives it), so the same bits."""
    v = x * _INVPIO2
    n = float(round(v))
    if n == 0.0:
        n = math.copysign(0.0, v)
    y0, y1 = _cody_waite(x, n)
    s, c = _ksin(y0, y1), _kcos(y0, y1)
    return ((s, c), (c, -s), (-s, -c), (-c, s))[int(n) & 3]


def sincos_many(x) -> tuple[np.ndarray, np.ndarray]:
    """(sin, cos) of an array of angles (radians) in one pass: the bits of :func:`sin` and :func:`cos`."""
    xa = np.atleast_1d(_arr(x))
    s, c = _sincos(xa)
    return s.reshape(np.shape(x)), c.reshape(np.shape(x))


def sin(x):
    """Sine (radians)."""
    if np.ndim(x) == 0 and math.isfinite(x):
        return _sincos1(float(x))[0]
    return _out(_sincos(np.atleast_1d(_arr(x)))[0].reshape(np.shape(x)), x)


def cos(x):
    """Cosine (radians)."""
    if np.ndim(x) == 0 and math.isfinite(x):
        return _sincos1(float(x))[1]
    return _out(_sincos(np.atleast_1d(_arr(x)))[1].reshape(np.shape(x)), x)


# ------------------------------------------------------------------ arctan, arctan2, arcsin, arccos
_ATANHI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01, 1.57079632679489655800e00)
_ATANLO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17, 6.12323399573676603587e-17)
_AT = (3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
       -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
       6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
       -3.65315727442169155270e-02, 1.62858201153657823623e-02)
_PI = 3.14159265358979311600e00
_PI_LO = 1.2246467991473531772e-16


def _atan(x):
    """arctan of an array (fdlibm's s_atan: table of 4 breakpoints + an odd polynomial)."""
    neg = x < 0
    a = np.abs(x)
    idx = np.select([a < 0.4375, a < 0.6875, a < 1.1875, a < 2.4375], [-1, 0, 1, 2], 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        xr = np.select([idx == -1, idx == 0, idx == 1, idx == 2],
                       [a, (2.0 * a - 1.0) / (2.0 + a), (a - 1.0) / (a + 1.0), (a - 1.5) / (1.0 + 1.5 * a)], -1.0 / a)
    z = xr * xr
    w = z * z
    s1 = z * _poly(w, _AT[0::2])
    s2 = w * _poly(w, _AT[1::2])
    hi, lo = np.asarray(_ATANHI)[np.maximum(idx, 0)], np.asarray(_ATANLO)[np.maximum(idx, 0)]
    r = np.where(idx < 0, xr - xr * (s1 + s2), hi - ((xr * (s1 + s2) - lo) - xr))
    r = np.where(a == np.inf, _ATANHI[3], r)
    return np.where(neg, -r, r)


def arctan2(y, x):
    """The angle of (x, y) in radians, -pi..pi, with atan2's quadrant rules for the finite cases."""
    ya, xa = np.broadcast_arrays(np.atleast_1d(_arr(y)), np.atleast_1d(_arr(x)))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _atan(np.abs(ya / xa))
    t = np.where((xa == 0) & (ya == 0), 0.0, np.where(xa == 0, _ATANHI[3], t))
    t = np.where(xa < 0, (_PI - (t - _PI_LO)), t)
    r = np.where(np.signbit(ya), -t, t)
    return _out(r.reshape(np.broadcast_shapes(np.shape(y), np.shape(x))), y, x)


def arcsin(x):
    """Arc sine for -1 <= x <= 1 (as atan2(x, sqrt((1 - x)(1 + x))))."""
    xa = _arr(x)
    return arctan2(xa, np.sqrt((1.0 - xa) * (1.0 + xa))) if np.ndim(x) else float(arctan2(float(xa), float(np.sqrt((1.0 - xa) * (1.0 + xa)))))


def arccos(x):
    """Arc cosine for -1 <= x <= 1 (as atan2(sqrt((1 - x)(1 + x)), x))."""
    xa = _arr(x)
    return arctan2(np.sqrt((1.0 - xa) * (1.0 + xa)), xa) if np.ndim(x) else float(arctan2(float(np.sqrt((1.0 - xa) * (1.0 + xa))), float(xa)))


# ------------------------------------------------------------------ exp, log, power
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_INVLN2 = 1.44269504088896338700e00
_P = (1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05,
      -1.65339022054652515390e-06, 4.13813679705723846039e-08)
_LG = (6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01, 2.222219843214978396e-01,
       1.818357216161805012e-01, 1.531383769920937332e-01, 1.479819860511658591e-01)
_SQRT2 = 1.4142135623730951


def exp(x):
    """e**x (fdlibm's e_exp: x = k ln2 + r, a rational form of exp(r), then ldexp)."""
    xa = np.clip(np.atleast_1d(_arr(x)), -746.0, 710.0)  # beyond: 0 and inf
    k = np.rint(xa * _INVLN2)
    hi = xa - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * _poly(t, _P)
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    return _out(np.ldexp(y, k.astype(np.int64)).reshape(np.shape(x)), x)


def log(x):
    """Natural logarithm for x > 0 (fdlibm's e_log: x = 2**k (1 + f), log(1 + f) from s = f / (2 + f))."""
    xa = np.atleast_1d(_arr(x))
    m, k = np.frexp(xa)  # xa = m 2**k, 0.5 <= m < 1
    low = m < (0.5 * _SQRT2)
    m = np.where(low, m * 2.0, m)
    k = np.where(low, k - 1, k).astype(float)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    R = z * _poly(w, _LG[0::2]) + w * _poly(w, _LG[1::2])
    hfsq = 0.5 * f * f
    r = k * _LN2_HI - ((hfsq - (s * (hfsq + R) + k * _LN2_LO)) - f)
    r = np.where(xa == 0, -np.inf, np.where(xa < 0, np.nan, r))
    return _out(r.reshape(np.shape(x)), x)


def power(x, p):
    """x**p for x > 0 (exp(p log x); integer p by repeated products, 0.5 by sqrt)."""
    xa, pa = _arr(x), _arr(p)
    if pa.ndim == 0 and float(pa) == 0.5:
        r = np.sqrt(xa)
    elif pa.ndim == 0 and float(pa).is_integer() and 0 <= float(pa) <= 8:
        r = np.ones_like(xa)
        for _ in range(int(pa)):
            r = r * xa
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(xa == 0.0, 0.0, exp(pa * log(np.where(xa == 0.0, 1.0, xa))))
    return _out(r, x, p)


def radians(deg):
    """Degrees -> radians (one correctly rounded product)."""
    return _out(_arr(deg) * (_PI / 180.0), deg)


def degrees(rad):
    """Radians -> degrees (one correctly rounded product)."""
    return _out(_arr(rad) * (180.0 / _PI), rad)
