"""The sEMG chain's IIR filters without importing ``scipy.signal``: design, ``sosfilt`` and ``sosfiltfilt``.

``import scipy.signal`` costs more than the rest of a job's imports together (it
pulls in scipy.special, scipy.optimize, scipy.interpolate, scipy.stats' pieces,
...), and the chain needs four small things of it: a Butterworth high-pass and a
notch as second-order sections, the steady state of a cascade, and the cascade's
recursion. Here they are with scipy's own arithmetic, step by step, so the
coefficients are the same bits as ``scipy.signal.butter(..., output="sos")``,
``iirnotch`` and ``tf2sos`` give (``tests/semg/test_iir.py`` compares them bit
for bit):

- design: the analog Butterworth prototype, the low-pass to high-pass map and the
  bilinear transform on zeros, poles and gain (``buttap``, ``lp2hp_zpk``,
  ``bilinear_zpk``), the notch in closed form (``iirnotch``), and scipy's
  "nearest" pairing of poles and zeros into sections (``zpk2sos``);
- filtering: the recursion itself is scipy's compiled ``_sosfilt`` kernel,
  loaded from its extension file without running ``scipy.signal/__init__.py``
  (a recursion has no vectorised numpy form that keeps the bits); where that file
  is not there (another scipy layout), ``scipy.signal.sosfilt`` is imported after
  all, with the same results. ``sosfilt_zi`` and ``sosfiltfilt`` (odd extension,
  forward and backward pass from the steady state) are scipy's steps in numpy.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from emgpost import lazy
from emgpost.types import FloatArray

__all__ = [
    "butter_highpass_sos",
    "iirnotch",
    "kernel_source",
    "sosfilt",
    "sosfilt_zi",
    "sosfiltfilt",
    "tf2sos",
    "zpk2sos",
]

ComplexArray = npt.NDArray[np.complex128]
Kernel = Callable[[FloatArray, FloatArray, FloatArray], None]


# --------------------------------------------------------------------------- the recursion


@functools.lru_cache(maxsize=1)
def _kernel() -> tuple[Kernel | None, str]:
    """scipy's compiled SOS recursion ``_sosfilt(sos, x, zi)`` (in place on x and zi), and where it came from."""
    already = "scipy.signal._sosfilt" in sys.modules
    module = lazy.extension("scipy.signal._sosfilt")
    if module is None:
        return None, "scipy.signal.sosfilt"
    return cast(Kernel, module._sosfilt), "scipy.signal._sosfilt" + ("" if already else " (loaded alone)")


def kernel_source() -> str:
    """Where the recursion comes from: scipy's extension loaded alone, or ``scipy.signal.sosfilt`` (imported)."""
    return _kernel()[1]


def sosfilt(sos: FloatArray, x: FloatArray, axis: int = -1, zi: FloatArray | None = None) -> Any:
    """``scipy.signal.sosfilt(sos, x, axis, zi)`` for float64: y, or (y, zf) when ``zi`` is given."""
    kernel = _kernel()[0]
    if kernel is None:
        from scipy import signal

        return signal.sosfilt(sos, x, axis=axis, zi=zi)
    sos = np.asarray(sos, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    n_sections = sos.shape[0]
    zi_shape = (n_sections, *x.shape[: axis % x.ndim], 2, *x.shape[axis % x.ndim + 1 :])
    if zi is not None:
        state = np.array(zi, dtype=np.float64)
        if state.shape != zi_shape:
            raise ValueError(f"zi must have shape {zi_shape}, got {state.shape}")
    else:
        state = np.zeros(zi_shape)
    axis = axis % x.ndim
    xm = np.moveaxis(x, axis, -1)
    zm = np.moveaxis(state, (0, axis + 1), (-2, -1))
    x_shape, z_shape = xm.shape, zm.shape
    y = np.array(np.reshape(xm, (-1, xm.shape[-1])), np.float64, order="C")
    z = np.ascontiguousarray(np.reshape(zm, (-1, n_sections, 2)))
    kernel(sos, y, z)
    out = np.moveaxis(y.reshape(x_shape), -1, axis)
    if zi is None:
        return out
    return out, np.moveaxis(z.reshape(z_shape), (-2, -1), (0, axis + 1))


def _lfilter_zi(b: FloatArray, a: FloatArray) -> FloatArray:
    """``scipy.signal.lfilter_zi`` of one section (a[0] != 0)."""
    if a[0] != 1.0:
        b = b / a[0]
        a = a / a[0]
    n = max(a.shape[0], b.shape[0])
    companion = np.zeros((n - 1, n - 1), dtype=a.dtype)
    companion[0] = -a[1:] / (1.0 * a[0])
    companion[list(range(1, n - 1)), list(range(0, n - 2))] = 1
    i_minus_a = np.eye(n - 1) - companion.T
    return cast(FloatArray, np.linalg.solve(i_minus_a, b[1:] - a[1:] * b[0]))


def sosfilt_zi(sos: FloatArray) -> FloatArray:
    """``scipy.signal.sosfilt_zi``: the cascade's state, (sections, 2), after a unit step held forever."""
    sos = np.asarray(sos, dtype=np.float64)
    zi = np.empty((sos.shape[0], 2))
    scale = 1.0
    for k in range(sos.shape[0]):
        b, a = sos[k, :3], sos[k, 3:]
        zi[k, ...] = scale * _lfilter_zi(b, a)
        scale *= np.sum(b) / np.sum(a)
    return zi


def _odd_ext(x: FloatArray, n: int) -> FloatArray:
    """scipy.signal's odd extension by ``n`` samples at both ends of the last axis."""
    left_end, left_ext = x[..., 0:1], x[..., n:0:-1]
    right_end, right_ext = x[..., -1:], x[..., -2 : -(n + 2) : -1]
    return np.concatenate((2 * left_end - left_ext, x, 2 * right_end - right_ext), axis=-1)


def sosfiltfilt(sos: FloatArray, x: FloatArray) -> FloatArray:
    """``scipy.signal.sosfiltfilt(sos, x, axis=-1)`` (odd padding of scipy's default length) of a 2-D (c, n) array."""
    sos = np.asarray(sos, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    n_sections = sos.shape[0]
    ntaps = 2 * n_sections + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    edge = ntaps * 3
    if x.shape[-1] <= edge:
        raise ValueError(f"The length of the input vector x must be greater than padlen, which is {edge}.")
    ext = _odd_ext(x, edge) if edge > 0 else x
    zi = sosfilt_zi(sos).reshape([n_sections] + [1] * (x.ndim - 1) + [2])
    y, _ = sosfilt(sos, ext, axis=-1, zi=zi * ext[..., 0:1])
    y, _ = sosfilt(sos, y[..., ::-1], axis=-1, zi=zi * y[..., -1:])
    y = y[..., ::-1]
    return cast(FloatArray, y[..., edge:-edge] if edge > 0 else y)


# --------------------------------------------------------------------------- design


def _poly(roots: Sequence[Any] | npt.NDArray[Any]) -> npt.NDArray[Any]:
    """scipy.signal's ``_polyutils.poly``: the monic polynomial with these roots, real when they pair up."""
    seq = np.atleast_1d(np.asarray(roots))
    if seq.shape[0] == 0:
        return np.atleast_1d(np.asarray(1.0, dtype=np.real(seq).dtype))
    a = np.ones((1,), dtype=seq.dtype)
    one = np.ones_like(seq[0])
    for zero in seq:
        a = np.convolve(a, np.stack((one, -zero)), mode="full")
    if np.iscomplexobj(a):
        r = np.asarray(seq, dtype=np.complex128)
        if np.all(np.sort(np.imag(r)) == np.sort(np.imag(np.conj(r)))):
            a = np.asarray(np.real(a)).copy()
    return a


def _single_zpksos(z: Sequence[Any], p: Sequence[Any]) -> FloatArray:
    """One section of unit gain from up to two zeros and poles (scipy's ``_single_zpksos``)."""
    sos = np.zeros(6)
    z_arr = np.atleast_1d(np.asarray(z))
    k = np.atleast_1d(np.asarray(1, dtype=np.result_type(np.real(z_arr), np.real(np.asarray(p)), 1)))
    b = np.multiply(k, _poly(z_arr))
    a = _poly(p)
    sos[3 - len(b) : 3] = b
    sos[6 - len(a) : 6] = a
    return sos


def _cplxreal(z: npt.NDArray[Any]) -> tuple[npt.NDArray[Any], npt.NDArray[Any]]:
    """scipy's ``_cplxreal``: the complex roots of positive imaginary part (sorted) and the real ones."""
    z = np.atleast_1d(z)
    if z.size == 0:
        return z, z
    tol = 100 * np.finfo((1.0 * z).dtype).eps
    z = z[np.lexsort((abs(z.imag), z.real))]
    real_indices = abs(z.imag) <= tol * abs(z)
    zr = z[real_indices].real
    if len(zr) == len(z):
        return np.array([]), zr
    z = z[~real_indices]
    zp, zn = z[z.imag > 0], z[z.imag < 0]
    if len(zp) != len(zn):
        raise ValueError("Array contains complex value with no matching conjugate.")
    same_real = np.diff(zp.real) <= tol * abs(zp[:-1])
    diffs = np.diff(np.concatenate(([0], same_real, [0])))
    for start, stop in zip(np.nonzero(diffs > 0)[0], np.nonzero(diffs < 0)[0] + 1, strict=True):
        for chunk in (zp[start:stop], zn[start:stop]):
            chunk[...] = chunk[np.lexsort([abs(chunk.imag)])]
    if any(abs(zp - zn.conj()) > tol * abs(zn)):
        raise ValueError("Array contains complex value with no matching conjugate.")
    return (zp + zn.conj()) / 2, zr


def _nearest(fro: npt.NDArray[Any], to: Any, which: str) -> int:
    """Index in ``fro`` of the root nearest ``to``: of any kind, or the nearest real or complex one."""
    order = np.argsort(np.abs(fro - to))
    if which == "any":
        return int(order[0])
    mask = np.isreal(fro[order])
    if which == "complex":
        mask = ~mask
    return int(order[np.nonzero(mask)[0][0]])


def _take(v: npt.NDArray[Any], i: int) -> tuple[Any, npt.NDArray[Any]]:
    return v[i], np.delete(v, i)


def _worst(p: npt.NDArray[Any]) -> int:
    """The pole closest to the unit circle (a digital filter's least damped), paired first."""
    return int(np.argmin(np.abs(1 - np.abs(p))))


def _pair_section(z: npt.NDArray[Any], p: npt.NDArray[Any]) -> tuple[FloatArray, npt.NDArray[Any], npt.NDArray[Any]]:
    """One section of scipy's "nearest" pairing: the worst pole with its nearest zeros; the roots left."""
    p1, p = _take(p, _worst(p))
    if np.isreal(p1) and np.isreal(p).sum() == 0:
        z1, z = _take(z, _nearest(z, p1, "real"))
        return _single_zpksos([z1, 0], [p1, 0]), z, p
    if len(p) + 1 == len(z) and not np.isreal(p1) and np.isreal(p).sum() == 1 and np.isreal(z).sum() == 1:
        z1, z = _take(z, _nearest(z, p1, "complex"))
        return _single_zpksos([z1, z1.conj()], [p1, p1.conj()]), z, p
    if np.isreal(p1):
        real = np.flatnonzero(np.isreal(p))
        p2, p = _take(p, int(real[_worst(p[real])]))
    else:
        p2 = p1.conj()
    if len(z) == 0:
        return _single_zpksos([], [p1, p2]), z, p
    z1, z = _take(z, _nearest(z, p1, "any"))
    if not np.isreal(z1):
        return _single_zpksos([z1, z1.conj()], [p1, p2]), z, p
    if len(z) == 0:
        return _single_zpksos([z1], [p1, p2]), z, p
    z2, z = _take(z, _nearest(z, p1, "real"))
    return _single_zpksos([z1, z2], [p1, p2]), z, p


def zpk2sos(z: npt.ArrayLike, p: npt.ArrayLike, k: float) -> FloatArray:
    """``scipy.signal.zpk2sos(z, p, k)`` of a digital filter ("nearest" pairing)."""
    z_arr, p_arr = np.asarray(z), np.asarray(p)
    k_arr = np.asarray(k)
    if len(z_arr) == len(p_arr) == 0:
        return np.asarray([[float(k_arr), 0.0, 0.0, 1.0, 0.0, 0.0]])
    p_arr = np.concatenate((p_arr, np.zeros(max(len(z_arr) - len(p_arr), 0))))
    z_arr = np.concatenate((z_arr, np.zeros(max(len(p_arr) - len(z_arr), 0))))
    n_sections = (max(len(p_arr), len(z_arr)) + 1) // 2
    if len(p_arr) % 2 == 1:
        p_arr = np.concatenate((p_arr, [0.0]))
        z_arr = np.concatenate((z_arr, [0.0]))
    z_arr = np.concatenate(_cplxreal(z_arr))
    p_arr = np.concatenate(_cplxreal(p_arr))
    if not np.isreal(k_arr):
        raise ValueError("k must be real")
    sos = np.zeros((n_sections, 6))
    for si in range(n_sections - 1, -1, -1):
        sos[si], z_arr, p_arr = _pair_section(z_arr, p_arr)
    sos[0][:3] *= k_arr.real
    return sos


def butter_highpass_sos(order: int, cutoff_hz: float, fs: float) -> FloatArray:
    """``scipy.signal.butter(order, cutoff_hz, btype="highpass", fs=fs, output="sos")``."""
    wn = np.asarray(cutoff_hz, dtype=np.float64) / (float(fs) / 2)
    if not 0 < wn < 1:
        raise ValueError(f"Digital filter critical frequencies must be 0 < Wn < fs/2 (fs={fs} -> fs/2={fs / 2})")
    n = int(order)
    z = np.asarray([], dtype=np.float64)  # the prototype (buttap): no zeros, poles on the left unit half-circle
    m = np.arange(-n + 1, n, 2, dtype=np.float64)
    p = -np.exp(1j * np.pi * m / (2 * n))
    k = 1.0
    warped = float(2 * 2.0 * np.tan(np.pi * wn / 2.0))  # pre-warped, at scipy's normalised fs = 2
    degree = p.shape[0] - z.shape[0]  # low-pass to high-pass (lp2hp_zpk): s -> warped / s
    z_hp = np.concatenate((warped / z, np.zeros(degree)))
    p_hp = warped / p
    k_hp = k * np.real(np.prod(-z) / np.prod(-p))
    fs2 = 2.0 * 2.0  # bilinear transform (bilinear_zpk), no pre-warp
    z_z = np.concatenate(((fs2 + z_hp) / (fs2 - z_hp), -np.ones(p_hp.shape[0] - z_hp.shape[0])))
    p_z = (fs2 + p_hp) / (fs2 - p_hp)
    k_z = k_hp * np.real(np.prod(fs2 - z_hp) / np.prod(fs2 - p_hp))
    return zpk2sos(z_z, p_z, float(k_z))


def iirnotch(f0: float, q: float, fs: float) -> tuple[FloatArray, FloatArray]:
    """``scipy.signal.iirnotch(f0, q, fs=fs)``: (b, a) of the second-order notch at ``f0`` Hz."""
    w0 = 2 * float(f0) / float(fs)
    if w0 > 1.0 or w0 < 0.0:
        raise ValueError("w0 should be such that 0 < w0 < 1")
    bw = w0 / float(q)
    bw = bw * np.pi
    w0 = w0 * np.pi
    beta = math.tan(bw / 2.0)
    gain = 1.0 / (1.0 + beta)
    b = gain * np.asarray([1.0, -2.0 * math.cos(w0), 1.0])
    a = np.asarray([1.0, -2.0 * gain * math.cos(w0), (2.0 * gain - 1.0)])
    return b, a


def tf2sos(b: FloatArray, a: FloatArray) -> FloatArray:
    """``scipy.signal.tf2sos(b, a)`` of a digital filter whose leading coefficients are not zero."""
    den = np.atleast_1d(np.asarray(a, dtype=np.float64))
    num = np.asarray(b, dtype=np.float64)
    num, den = num / den[0], den / den[0]
    k = num[0]
    return zpk2sos(np.roots(num / num[0]), np.roots(den), float(k))
