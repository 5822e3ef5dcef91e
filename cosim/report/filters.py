"""Butterworth filters as second-order sections, run chunk by chunk: the metrics' high-pass
(chattering) and band-pass (limit cycles) filters.

Why not ``scipy.signal`` (``butter``, ``sosfilt``, ``sosfilt_zi``, ``sosfreqz``), which
the tests check this module against: importing it takes 0.6 s on a quiet 2-core machine,
more than a whole 30 s run steps in, and every run computes these metrics. The design
here is the textbook one scipy follows (the analog prototype's poles, the frequency
transformation, the bilinear transform with pre-warping), done in closed form for the
even orders the metrics use; the filtering runs in a small C kernel (``native/sections.c``)
whose arithmetic is scipy's ``sosfilt``'s, operation for operation, compiled on first use
like the step loop. Where no C compiler is found, ``scipy.signal.sosfilt`` filters
instead, with the same numbers.
"""
from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).parent / "native" / "sections.c"

_kernel: ctypes.CDLL | None = None
_kernel_tried = False


def butterworth(order: int, band: float | tuple[float, float], fs: float) -> np.ndarray:
    """A digital Butterworth high-pass (``band`` a cutoff) or band-pass (``band`` a pair)
    filter as second-order sections, one row ``b0 b1 b2 1 a1 a2`` each: what
    ``scipy.signal.butter(order, band, "highpass" or "bandpass", fs=fs, output="sos")``
    returns, to rounding.

    Parameters
    ----------
    order : int
        Even, >= 2: the prototype's order (a band-pass has twice as many poles).
    band : float or (float, float)
        Hz, below the Nyquist frequency ``fs / 2``.
    fs : float
        Hz, the sample rate.

    Raises
    ------
    ValueError
        For an odd order or a band outside (0, fs / 2).
    """
    edges = np.atleast_1d(np.asarray(band, dtype=float))
    if order < 2 or order % 2:
        raise ValueError(f"order {order}: the sections need an even order >= 2")
    if len(edges) not in (1, 2) or not np.all((edges > 0) & (edges < fs / 2)) or \
            (len(edges) == 2 and not edges[0] < edges[1]):
        raise ValueError(f"band {band}: must lie in (0, {fs / 2:g}) Hz, increasing")
    fs2 = 2.0 * fs
    warped = fs2 * np.tan(np.pi * edges / fs)  # rad/s, so that the digital edges fall on band
    k = np.arange(order)
    prototype = np.exp(1j * np.pi * (2 * k + order + 1) / (2 * order))  # unit cutoff, |p| = 1
    # Either transformation leaves `order` zeros at s = 0.
    if len(warped) == 1:  # s -> wc / s: the gain stays 1
        poles = warped[0] / prototype
        gain = 1.0
    else:  # s -> (s^2 + w0^2) / (s bw)
        bw, w0_squared = warped[1] - warped[0], warped[0] * warped[1]
        half = prototype * bw / 2
        root = np.sqrt(half ** 2 - w0_squared)
        poles = np.concatenate((half + root, half - root))
        gain = bw ** order
    # bilinear transform: s = 0 maps to z = 1, the zeros at infinity to z = -1
    gain *= float(np.real(fs2 ** order / np.prod(fs2 - poles)))
    digital = (fs2 + poles) / (fs2 - poles)
    zeros = [1.0] * order + [-1.0] * (len(poles) - order)
    upper = digital[digital.imag > 0]  # one of each conjugate pair
    upper = upper[np.argsort(np.abs(upper))]  # the poles nearest the unit circle last
    sections = np.zeros((len(upper), 6))
    # As scipy's zpk2sos pairs them: from the pole nearest the unit circle, each pair of
    # poles takes the two remaining zeros nearest to it; the gain goes into the first.
    for i in range(len(upper) - 1, -1, -1):
        pole = upper[i]
        zeros.sort(key=lambda zero: abs(zero - pole))
        first, second = zeros.pop(0), zeros.pop(0)
        sections[i, :3] = [1.0, -(first + second), first * second]
        sections[i, 3:] = [1.0, -2.0 * pole.real, abs(pole) ** 2]
    sections[0, :3] *= gain
    return sections


def steady_state(sections: np.ndarray) -> np.ndarray:
    """The sections' state (one row of two per section) at rest under a constant input of 1,
    what ``scipy.signal.sosfilt_zi`` returns: scaled by the first sample, a filter that starts
    there has no start-up transient."""
    state = np.zeros((len(sections), 2))
    level = 1.0  # the input of each section at rest
    for i, (b0, b1, b2, _, a1, a2) in enumerate(sections):
        out = level * (b0 + b1 + b2) / (1.0 + a1 + a2)
        state[i] = [out - b0 * level, b2 * level - a2 * out]
        level = out
    return state


def gain_at(sections: np.ndarray, frequency: float, fs: float) -> float:
    """|H| at ``frequency`` Hz (``abs(scipy.signal.sosfreqz(..., worN=[frequency]))``)."""
    z = np.exp(-2j * math.pi * frequency / fs)  # z^-1 on the unit circle
    b = sections[:, 0] + sections[:, 1] * z + sections[:, 2] * z * z
    a = sections[:, 3] + sections[:, 4] * z + sections[:, 5] * z * z
    return float(abs(np.prod(b / a)))


class SectionFilter:
    """Second-order sections applied to a signal given chunk by chunk, starting at rest on
    its first sample.

    Parameters
    ----------
    sections : ndarray, shape (n, 6)
        From :func:`butterworth`.
    """

    def __init__(self, sections: np.ndarray) -> None:
        self.sections = np.ascontiguousarray(sections, dtype=float)
        self.state: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The filtered chunk ``x``; the state carries to the next chunk."""
        x = np.ascontiguousarray(x, dtype=float)
        if self.state is None:
            self.state = steady_state(self.sections) * x[0]
        kernel = _load_kernel()
        if kernel is None:
            from scipy.signal import sosfilt  # no C compiler: the same arithmetic, in scipy

            y, self.state = sosfilt(self.sections, x, zi=self.state)
            return y
        y = np.empty_like(x)
        kernel.sos_filter(self.sections.ctypes.data, len(self.sections), self.state.ctypes.data,
                          x.ctypes.data, y.ctypes.data, len(x))
        return y


def _load_kernel() -> ctypes.CDLL | None:
    """The compiled ``sos_filter`` (compiled once per source and flags), or None without a C
    compiler."""
    global _kernel, _kernel_tried
    if not _kernel_tried:
        _kernel_tried = True
        from cosim.fmus.compiler import cached_library
        from cosim.master.native.build import FLAGS  # -ffp-contract=off: scipy's rounding

        try:
            _kernel = ctypes.CDLL(str(cached_library(SOURCE, FLAGS)))
        except (OSError, RuntimeError):
            _kernel = None
        else:
            _kernel.sos_filter.restype = None
            _kernel.sos_filter.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                                           ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t]
    return _kernel
