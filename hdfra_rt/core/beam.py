"""Assumed modes of the flexible link 3 (Euler-Bernoulli, the paper's eq. 3). Shared by the
controller (nominal model, strain-to-modal reconstruction) and the plant (hil imports it).


The paper's shape functions are the pinned-free eigenfunctions
    phi_i(l) = sin(b_i l) + (sin(b_i L) / sinh(b_i L)) sinh(b_i l),
with b_i L the roots of tan(bL) = tanh(bL) (3.926602, 7.068583), printed as
alpha_i = (i + 0.25) pi / L, the usual asymptotic form of those roots. We use the exact
roots. The modal integrals the Lagrangian needs are computed here by Gauss-Legendre
quadrature (exact to machine precision for these smooth functions).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

N_MODES = 2


def pinned_free_roots(n: int = N_MODES) -> np.ndarray:
    """Roots beta*L of tan(x) = tanh(x), x > 0 (pinned-free beam)."""
    roots = []
    for i in range(1, n + 1):
        guess = (i + 0.25) * math.pi
        f = lambda x: math.tan(x) - math.tanh(x)  # noqa: E731
        roots.append(brentq(f, guess - 0.3, guess + 0.3, xtol=1e-15))
    return np.array(roots)


def clamped_free_roots(n: int = N_MODES) -> np.ndarray:
    """Roots of 1 + cos(x) cosh(x) = 0 (clamped-free beam), for reference figures."""
    roots = []
    guesses = [1.875, 4.694, 7.855, 10.996]
    for i in range(n):
        f = lambda x: 1.0 + math.cos(x) * math.cosh(x)  # noqa: E731
        roots.append(brentq(f, guesses[i] - 0.3, guesses[i] + 0.3, xtol=1e-15))
    return np.array(roots)


def beam_frequency_hz(root: float, ei: float, rho_a: float, length: float) -> float:
    return root**2 * math.sqrt(ei / (rho_a * length**4)) / (2.0 * math.pi)


@dataclass(frozen=True)
class ModalShapes:
    """Pinned-free shapes on [0, L] and their integrals (unit density, unit EI)."""

    length: float
    beta: np.ndarray  # (2,) 1/m

    @classmethod
    def pinned_free(cls, length: float) -> "ModalShapes":
        return cls(length, pinned_free_roots() / length)

    def phi(self, l: np.ndarray | float) -> np.ndarray:
        l = np.asarray(l, dtype=float)
        b, L = self.beta[:, None], self.length
        ratio = np.sin(b * L) / np.sinh(b * L)
        return np.sin(b * l) + ratio * np.sinh(b * l)

    def phi_dd(self, l: np.ndarray | float) -> np.ndarray:
        """Second derivative d^2 phi / dl^2 (curvature per unit modal coordinate)."""
        l = np.asarray(l, dtype=float)
        b, L = self.beta[:, None], self.length
        ratio = np.sin(b * L) / np.sinh(b * L)
        return b**2 * (-np.sin(b * l) + ratio * np.sinh(b * l))

    def integrals(self, n_points: int = 200) -> dict[str, np.ndarray | float]:
        x, w = np.polynomial.legendre.leggauss(n_points)
        l = 0.5 * self.length * (x + 1.0)
        w = 0.5 * self.length * w
        phi = self.phi(l)
        pdd = self.phi_dd(l)
        return {
            "int_phi": phi @ w,
            "int_l_phi": (phi * l) @ w,
            "int_phi_phi": (phi[:, None, :] * phi[None, :, :]) @ w,
            "int_phidd_sq": (pdd**2) @ w,
            "phi_tip": self.phi(self.length)[:, 0] if np.ndim(self.phi(self.length)) > 1 else self.phi(self.length),
        }
