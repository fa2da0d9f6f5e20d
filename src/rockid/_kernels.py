"""Compiled RK4 with output sensitivities, for output error (numba).

Output error simulates the model and its parameter sensitivities on the sample
grid dozens of times a fit; in plain Python that is ~100x slower than the
rest of the fit. numba compiles this one loop (cached on disk); nothing else in
rockid depends on it.

State z = (x, v, dx/dtheta_j, dv/dtheta_j) for theta = (coefficients, x0, v0).
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _deriv(z, c, E, uu, nt, npar, dz):
    x = z[0]
    v = z[1]
    ax = abs(x)
    av = abs(v)
    sx = 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)
    sv = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    f = 0.0
    fx = 0.0
    fv = 0.0
    g = np.empty(nt)
    for k in range(nt):
        p, q, r, s, m = E[k, 0], E[k, 1], E[k, 2], E[k, 3], E[k, 4]
        um = uu if m > 0 else 1.0
        base = um
        if r:
            base *= ax**r
        if s:
            base *= av**s
        xp = x**p if p else 1.0
        vq = v**q if q else 1.0
        val = xp * vq * base
        g[k] = val
        dx = 0.0
        dv = 0.0
        if p:
            dx += p * (x ** (p - 1)) * vq * base
        if r:
            dx += r * sx * xp * vq * um * (ax ** (r - 1)) * (av**s if s else 1.0)
        if q:
            dv += q * xp * (v ** (q - 1)) * base
        if s:
            dv += s * sv * xp * vq * um * (av ** (s - 1)) * (ax**r if r else 1.0)
        f += c[k] * val
        fx += c[k] * dx
        fv += c[k] * dv
    dz[0] = v
    dz[1] = f
    for j in range(npar):
        sxj = z[2 + j]
        svj = z[2 + npar + j]
        dz[2 + j] = svj
        extra = g[j] if j < nt else 0.0
        dz[2 + npar + j] = fx * sxj + fv * svj + extra


@nb.njit(cache=True)
def simulate_sens(c, E, x0, v0, dt, n, u, nsub):
    """chi(t_i) - trim and its sensitivities on n samples of step dt (RK4, nsub substeps)."""
    nt = c.size
    npar = nt + 2
    size = 2 + 2 * npar
    z = np.zeros(size)
    z[0] = x0
    z[1] = v0
    z[2 + nt] = 1.0
    z[2 + npar + nt + 1] = 1.0
    xs = np.empty(n)
    S = np.empty((n, npar))
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    tmp = np.empty(size)
    h = dt / nsub
    xs[0] = z[0]
    for j in range(npar):
        S[0, j] = z[2 + j]
    for i in range(n - 1):
        for sub in range(nsub):
            # input linearly interpolated inside the sample interval
            f0 = sub / nsub
            fm = (sub + 0.5) / nsub
            f1 = (sub + 1.0) / nsub
            u0 = u[i] + (u[i + 1] - u[i]) * f0
            um = u[i] + (u[i + 1] - u[i]) * fm
            u1 = u[i] + (u[i + 1] - u[i]) * f1
            _deriv(z, c, E, u0, nt, npar, k1)
            for q in range(size):
                tmp[q] = z[q] + 0.5 * h * k1[q]
            _deriv(tmp, c, E, um, nt, npar, k2)
            for q in range(size):
                tmp[q] = z[q] + 0.5 * h * k2[q]
            _deriv(tmp, c, E, um, nt, npar, k3)
            for q in range(size):
                tmp[q] = z[q] + h * k3[q]
            _deriv(tmp, c, E, u1, nt, npar, k4)
            for q in range(size):
                z[q] += h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
        if not np.isfinite(z[0]) or abs(z[0]) > 1e6:
            for r in range(i + 1, n):
                xs[r] = np.nan
                for j in range(npar):
                    S[r, j] = np.nan
            return xs, S
        xs[i + 1] = z[0]
        for j in range(npar):
            S[i + 1, j] = z[2 + j]
    return xs, S


def warm_up() -> None:
    simulate_sens(np.array([-1.0]), np.array([[1, 0, 0, 0, 0]], dtype=np.int64), 0.1, 0.0,
                  0.01, 3, np.zeros(3), 1)


def exponents(terms) -> np.ndarray:
    return np.array([[t.p, t.q, t.r, t.s, t.m] for t in terms], dtype=np.int64).reshape(-1, 5)
