"""Real Fourier basis and the alternating frequency-time (AFT) scheme (thesis §3.2.2, Eqs 3.7-3.8).

A periodic signal of fundamental frequency omega is written with H harmonics as
``x(t) = a_0 + sum_k (c_k cos k omega t + s_k sin k omega t)``; its coefficient
vector is ``[a_0, c_1, s_1, ..., c_H, s_H]`` (length 2H+1).  Several signals are
stored harmonic-major as an array ``(2H+1, m)``.

The AFT evaluates the nonlinear force on ``n_time`` equally spaced samples of one
period and projects it back.  For a polynomial force of degree p the projection
is exact (no aliasing) when ``n_time >= (p + 1) H + 1``; this also makes the
Galerkin matrix of df/dx, needed by the Jacobian (Eqs 3.15-3.17) and the Hill
matrix (Eq 3.20), exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import ParameterError


def default_time_samples(harmonics: int, degree: int | None, oversample: int = 16) -> int:
    """AFT samples: exact ``(p+1)H+1`` for polynomials of degree p, else ``oversample (2H+1)``."""
    if degree is None:
        return max(64, oversample * (2 * harmonics + 1))
    return max((degree + 1) * harmonics + 1, 2 * harmonics + 1, 4)


@dataclass(frozen=True)
class FourierBasis:
    """Synthesis ``E`` (n_time, 2H+1), analysis ``P`` (2H+1, n_time) and derivative ``D``.

    ``x(t_j) = E @ a``, ``a = P @ x(t_j)``, and the coefficients of dx/dt are
    ``omega * D @ a`` (``c_k' = k s_k``, ``s_k' = -k c_k``).
    """

    harmonics: int
    n_time: int
    E: np.ndarray
    P: np.ndarray
    D: np.ndarray
    k: np.ndarray

    @property
    def size(self) -> int:
        """Number of real coefficients per signal, ``2H + 1``."""
        return 2 * self.harmonics + 1

    def synthesize(self, a: np.ndarray) -> np.ndarray:
        """Time samples ``(n_time, ...)`` of the signals with coefficients ``a`` ``(2H+1, ...)`` (Eq. 3.7)."""
        return self.E @ a

    def analyse(self, x: np.ndarray) -> np.ndarray:
        """Fourier coefficients ``(2H+1, ...)`` of time samples ``x`` ``(n_time, ...)`` (the AFT projection)."""
        return self.P @ x


@lru_cache(maxsize=64)
def fourier_basis(harmonics: int, n_time: int) -> FourierBasis:
    """Cached :class:`FourierBasis` for H harmonics on n_time samples."""
    H = int(harmonics)
    if H < 1:
        raise ParameterError(f"harmonics must be >= 1, got {harmonics}")
    if n_time < 2 * H + 1:
        raise ParameterError(f"n_time must be >= 2H+1 = {2 * H + 1}, got {n_time}")
    theta = 2.0 * np.pi * np.arange(n_time) / n_time
    cols = [np.ones(n_time)]
    k = [0]
    for h in range(1, H + 1):
        cols += [np.cos(h * theta), np.sin(h * theta)]
        k += [h, h]
    E = np.stack(cols, axis=1)
    P = E.T * (2.0 / n_time)
    P[0] *= 0.5
    D = np.zeros((2 * H + 1, 2 * H + 1))
    for h in range(1, H + 1):
        D[2 * h - 1, 2 * h] = h
        D[2 * h, 2 * h - 1] = -h
    for arr in (E, P, D):
        arr.setflags(write=False)
    return FourierBasis(H, n_time, E, P, D, np.array(k))


def row_harmonics(harmonics: int) -> np.ndarray:
    """The harmonic of each row of the real coefficients (2H+1, ...): 0 for the mean, h for the cosine and the sine
    of harmonic h (rows 2h-1, 2h).  ``row_harmonics(H) % 2 == 0`` marks the even harmonics, the mean included."""
    return (np.arange(2 * harmonics + 1) + 1) // 2


def to_complex(a: np.ndarray) -> np.ndarray:
    """Real coefficients (2H+1, ...) to complex amplitudes X_k (H+1, ...), ``x = Re sum X_k e^{ik omega t}``."""
    a = np.asarray(a)
    out = np.empty((a.shape[0] // 2 + 1,) + a.shape[1:], dtype=complex)
    out[0] = a[0]
    out[1:] = a[1::2] - 1j * a[2::2]
    return out


def to_real(X: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_complex` (imaginary part of X_0 discarded)."""
    X = np.asarray(X)
    H = X.shape[0] - 1
    out = np.empty((2 * H + 1,) + X.shape[1:])
    out[0] = X[0].real
    out[1::2] = X[1:].real
    out[2::2] = -X[1:].imag
    return out


def evaluate(a: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Signal(s) of real coefficients ``a`` (2H+1, ...) at phases ``theta`` (omega t), shape (len(theta), ...)."""
    a = np.asarray(a)
    H = (a.shape[0] - 1) // 2
    h = np.arange(1, H + 1)
    ang = np.outer(theta, h)
    E = np.empty((len(theta), 2 * H + 1))
    E[:, 0] = 1.0
    E[:, 1::2] = np.cos(ang)
    E[:, 2::2] = np.sin(ang)
    return np.tensordot(E, a, axes=(1, 0))
