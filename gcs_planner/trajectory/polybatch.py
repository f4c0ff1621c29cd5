"""Batched polynomial helpers: :func:`.reintegration.outside_integral` over many polynomials of
one degree, their roots from one stacked eigenvalue call instead of ``np.roots`` per polynomial
(the mesh errors' control-impulse criterion evaluates it for every interval whose control may
leave its limits; each ``np.roots`` costs ~0.1 ms of wrapper overhead)."""

from __future__ import annotations

import numpy as np

from gcs_planner.trajectory.reintegration import outside_between, outside_integral


def _real_roots01(p: np.ndarray) -> list[list[float]]:
    """Per row of ``p`` (B, n), n ≥ 2, non-zero leading and constant coefficients: the real roots
    in (0, 1) (imaginary part below 1e-9), as ``np.roots`` finds them (the same companion
    matrix, the same LAPACK eigenvalue routine)."""
    b, n = p.shape
    comp = np.zeros((b, n - 1, n - 1))
    comp[:, 0, :] = -p[:, 1:] / p[:, :1]
    if n > 2:
        idx = np.arange(n - 2)
        comp[:, idx + 1, idx] = 1.0
    r = np.linalg.eigvals(comp)
    ok = (np.abs(r.imag) < 1e-9) & (r.real > 0.0) & (r.real < 1.0)
    return [r.real[i, ok[i]].tolist() for i in range(b)]


def outside_integrals(c: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``outside_integral(c[i], lo, hi)`` for every row of ``c`` (B, n), highest power first."""
    c = np.asarray(c, float)
    out = np.zeros(len(c))
    if c.shape[1] < 2:
        v = c[:, 0]
        return np.maximum(v - hi, 0.0) + np.maximum(lo - v, 0.0)
    plo = c.copy()
    plo[:, -1] -= lo
    phi = c.copy()
    phi[:, -1] -= hi
    # np.roots trims leading / trailing zero coefficients: such rows go the scalar way
    fast = (c[:, 0] != 0.0) & (plo[:, -1] != 0.0) & (phi[:, -1] != 0.0)
    fi = np.nonzero(fast)[0]
    roots_lo = _real_roots01(plo[fi]) if fi.size else []
    roots_hi = _real_roots01(phi[fi]) if fi.size else []
    n = c.shape[1]
    div = np.arange(n, 0, -1)
    for j, i in enumerate(fi):
        row = c[i]
        prim = np.concatenate((row / div, [0.0])).tolist()
        coeffs = row.tolist()
        edges = sorted({0.0, 1.0, *roots_lo[j], *roots_hi[j]})
        out[i] = outside_between(coeffs, prim, edges, lo, hi)
    for i in np.nonzero(~fast)[0]:
        out[i] = outside_integral(c[i], lo, hi)
    return out
