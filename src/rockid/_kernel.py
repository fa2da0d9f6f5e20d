"""The compiled part of :mod:`rockid.dynamics` (numba; imported on first use).

Kept apart so that importing :mod:`rockid.dynamics` -- for its constants, its
types, and the light numpy integrator of :func:`rockid.dynamics.simulate_segments`
-- does not import numba or load the compiled cache (about 1 s a process), a
cost the command line should pay only when it integrates with the kernel. See
:mod:`rockid.dynamics` for the method.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

MAX_SUBSTEPS = 100_000  # per sample interval: a wildly unstable trial model stops here
BLOWUP = 1e6  # |x| beyond this is divergence: the rest of the output is NaN
TINY = 1e-290  # smaller states and sensitivities are zero (no subnormal arithmetic)
#: the cubic Hermite root is bisected to this share of the step: the interpolant is
#: itself only ~1e-4 of the step from the crossing, which Newton then polishes
HERMITE_TOL = 1e-9
#: a crossing's Newton correction below this share of the step ends the search by
#: extrapolation (its square, ~1e-14 of the step, is the next correction's size)
EXTRAPOLATE = 1e-7

# Dormand & Prince's 8(5,3) propagating formula (Hairer, Norsett & Wanner): the
# coefficients of scipy.integrate's DOP853, stages 1..12 (no error estimate is used).
# _rk has the A and B combinations written out as literals from these (numba folds
# them); tests/test_dynamics.py checks both against scipy's tableau.
_A = np.zeros((12, 12))
_A[1, [0]] = [0.05260015195876773]
_A[2, [0, 1]] = [0.0197250569845379, 0.0591751709536137]
_A[3, [0, 2]] = [0.02958758547680685, 0.08876275643042054]
_A[4, [0, 2, 3]] = [0.2413651341592667, -0.8845494793282861, 0.924834003261792]
_A[5, [0, 3, 4]] = [0.037037037037037035, 0.17082860872947386, 0.12546768756682242]
_A[6, [0, 3, 4, 5]] = [0.037109375, 0.17025221101954405, 0.06021653898045596, -0.017578125]
_A[7, [0, 3, 4, 5, 6]] = [
    0.03709200011850479, 0.17038392571223998, 0.10726203044637328, -0.015319437748624402,
    0.008273789163814023]
_A[8, [0, 3, 4, 5, 6, 7]] = [
    0.6241109587160757, -3.3608926294469414, -0.868219346841726, 27.59209969944671,
    20.154067550477894, -43.48988418106996]
_A[9, [0, 3, 4, 5, 6, 7, 8]] = [
    0.47766253643826434, -2.4881146199716677, -0.590290826836843, 21.230051448181193,
    15.279233632882423, -33.28821096898486, -0.020331201708508627]
_A[10, [0, 3, 4, 5, 6, 7, 8, 9]] = [
    -0.9371424300859873, 5.186372428844064, 1.0914373489967295, -8.149787010746927,
    -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196]
_A[11, [0, 3, 4, 5, 6, 7, 8, 9, 10]] = [
    2.273310147516538, -10.53449546673725, -2.0008720582248625, -17.9589318631188,
    27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303,
    0.6433927460157636]
_B = np.array([
    0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
    -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034,
    0.04471061572777259])
_C = np.array([
    0.0, 0.05260015195876773, 0.0789002279381516, 0.1183503419072274, 0.2816496580927726,
    0.3333333333333333, 0.25, 0.3076923076923077, 0.6512820512820513, 0.6, 0.8571428571428571,
    1.0])




# -- the compiled kernel -----------------------------------------------------------------
@nb.njit(cache=True)
def _ipow(b, n):
    out = 1.0
    for _ in range(n):
        out *= b
    return out


@nb.njit(cache=True)
def _sgn(a):
    return 1.0 if a > 0 else (-1.0 if a < 0 else 0.0)


@nb.njit(cache=True)
def _moment(c, E, x, v, u, sxf, svf, g):
    """(F, F_x, F_v) at one state; term values into g.

    ``sxf``/``svf`` != 0 force the side of the x / x' kink (one-sided evaluation
    inside a step known not to cross it): |x| is then continued as sxf * x.
    """
    sx = sxf if sxf != 0.0 else _sgn(x)
    sv = svf if svf != 0.0 else _sgn(v)
    ax = sx * x
    av = sv * v
    f = 0.0
    fx = 0.0
    fv = 0.0
    for k in range(c.size):
        p = E[k, 0]
        q = E[k, 1]
        r = E[k, 2]
        s = E[k, 3]
        um = u if E[k, 4] > 0 else 1.0
        bx = _ipow(x, p) * _ipow(ax, r)
        bv = _ipow(v, q) * _ipow(av, s)
        g[k] = bx * bv * um
        dbx = 0.0
        if p > 0:
            dbx += p * _ipow(x, p - 1) * _ipow(ax, r)
        if r > 0:
            dbx += r * sx * _ipow(x, p) * _ipow(ax, r - 1)
        dbv = 0.0
        if q > 0:
            dbv += q * _ipow(v, q - 1) * _ipow(av, s)
        if s > 0:
            dbv += s * sv * _ipow(v, q) * _ipow(av, s - 1)
        f += c[k] * g[k]
        fx += c[k] * dbx * bv * um
        fv += c[k] * bx * dbv * um
    return f, fx, fv


@nb.njit(cache=True)
def _pmax(E):
    pmax = 1
    for k in range(E.shape[0]):
        for col in range(4):
            pmax = max(pmax, E[k, col])
    return pmax


@nb.njit(cache=True)
def _rk(z0, h, ua, du, c, E, npar, sxf, svf, K, g, P, tmp, out):
    """One DOP853 (8th-order) step of length h from z0 into out; u = ua + du * tau.

    Returns rho (see _rho) at the step's last stage, an estimate at t + h.
    z = (x, v, s_x[npar], s_v[npar]) with theta = (D_1..D_n, x0, v0). The term
    evaluation is written into the stage loop rather than called: numba's calls
    with array arguments cost more than a three-term right-hand side. Powers come
    from one table per stage (x^k, |x|^k, v^k, |v|^k for k up to the largest
    exponent), so a term costs four loads.
    """
    nt = c.size
    size = z0.size
    pmax = P.shape[1] - 1  # P rows: x^k, v^k, |x|^k, |v|^k
    for i in range(12):
        # tmp = z0 + h * sum_j A[i, j] K[j] (the tableau's non-zeros, written out)
        if i == 0:
            for q in range(size):
                tmp[q] = z0[q]
        elif i == 1:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.05260015195876773 * K[0, q])
        elif i == 2:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.0197250569845379 * K[0, q] + 0.0591751709536137 * K[1,
                    q])
        elif i == 3:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.02958758547680685 * K[0, q] + 0.08876275643042054 * K[2,
                    q])
        elif i == 4:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.2413651341592667 * K[0, q] + -0.8845494793282861 * K[2,
                    q] + 0.924834003261792 * K[3, q])
        elif i == 5:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.037037037037037035 * K[0, q] + 0.17082860872947386 *
                    K[3, q] + 0.12546768756682242 * K[4, q])
        elif i == 6:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.037109375 * K[0, q] + 0.17025221101954405 * K[3, q] +
                    0.06021653898045596 * K[4, q] + -0.017578125 * K[5, q])
        elif i == 7:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.03709200011850479 * K[0, q] + 0.17038392571223998 * K[3,
                    q] + 0.10726203044637328 * K[4, q] + -0.015319437748624402 * K[5, q] +
                    0.008273789163814023 * K[6, q])
        elif i == 8:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.6241109587160757 * K[0, q] + -3.3608926294469414 * K[3,
                    q] + -0.868219346841726 * K[4, q] + 27.59209969944671 * K[5, q] +
                    20.154067550477894 * K[6, q] + -43.48988418106996 * K[7, q])
        elif i == 9:
            for q in range(size):
                tmp[q] = z0[q] + h * (0.47766253643826434 * K[0, q] + -2.4881146199716677 * K[3,
                    q] + -0.590290826836843 * K[4, q] + 21.230051448181193 * K[5, q] +
                    15.279233632882423 * K[6, q] + -33.28821096898486 * K[7, q] +
                    -0.020331201708508627 * K[8, q])
        elif i == 10:
            for q in range(size):
                tmp[q] = z0[q] + h * (-0.9371424300859873 * K[0, q] + 5.186372428844064 * K[3,
                    q] + 1.0914373489967295 * K[4, q] + -8.149787010746927 * K[5, q] +
                    -18.52006565999696 * K[6, q] + 22.739487099350505 * K[7, q] + 2.4936055526796523
                    * K[8, q] + -3.0467644718982196 * K[9, q])
        elif i == 11:
            for q in range(size):
                tmp[q] = z0[q] + h * (2.273310147516538 * K[0, q] + -10.53449546673725 * K[3, q]
                    + -2.0008720582248625 * K[4, q] + -17.9589318631188 * K[5, q] +
                    27.94888452941996 * K[6, q] + -2.8589982771350235 * K[7, q] + -8.87285693353063
                    * K[8, q] + 12.360567175794303 * K[9, q] + 0.6433927460157636 * K[10, q])
        x = tmp[0]
        v = tmp[1]
        u = ua + du * _C[i] * h
        sx = sxf if sxf != 0.0 else (1.0 if x > 0 else (-1.0 if x < 0 else 0.0))
        sv = svf if svf != 0.0 else (1.0 if v > 0 else (-1.0 if v < 0 else 0.0))
        P[0, 0] = 1.0
        P[1, 0] = 1.0
        P[2, 0] = 1.0
        P[3, 0] = 1.0
        for e in range(1, pmax + 1):
            P[0, e] = P[0, e - 1] * x
            P[1, e] = P[1, e - 1] * v
            P[2, e] = P[2, e - 1] * (sx * x)
            P[3, e] = P[3, e - 1] * (sv * v)
        f = 0.0
        fx = 0.0
        fv = 0.0
        for k in range(nt):
            p = E[k, 0]
            qq = E[k, 1]
            r = E[k, 2]
            s = E[k, 3]
            um = u if E[k, 4] > 0 else 1.0
            bx = P[0, p] * P[2, r]
            bv = P[1, qq] * P[3, s]
            val = bx * bv * um
            g[k] = val
            f += c[k] * val
            if npar > 0 or i == 11:
                dbx = 0.0
                if p > 0:
                    dbx += p * P[0, p - 1] * P[2, r]
                if r > 0:
                    dbx += r * sx * P[0, p] * P[2, r - 1]
                dbv = 0.0
                if qq > 0:
                    dbv += qq * P[1, qq - 1] * P[3, s]
                if s > 0:
                    dbv += s * sv * P[1, qq] * P[3, s - 1]
                fx += c[k] * dbx * bv * um
                fv += c[k] * bx * dbv * um
        K[i, 0] = v
        K[i, 1] = f
        for j in range(npar):
            K[i, 2 + j] = tmp[2 + npar + j]
            K[i, 2 + npar + j] = (fx * tmp[2 + j] + fv * tmp[2 + npar + j]
                                  + (g[j] if j < nt else 0.0))
    for q in range(size):
        out[q] = z0[q] + h * (0.054293734116568765 * K[0, q] + 4.450312892752409 * K[5, q] +
            1.8915178993145003 * K[6, q] + -5.801203960010585 * K[7, q] + 0.3111643669578199 * K[8,
            q] + -0.1521609496625161 * K[9, q] + 0.20136540080403034 * K[10, q] +
            0.04471061572777259 * K[11, q])
    # the last stage sits at t + h: its Jacobian gives the next interval's rho for free
    return 0.5 * abs(fv) + math.sqrt(abs(0.25 * fv * fv + fx))


@nb.njit(cache=True)
def _hermite_root(y0, y1, d0, d1, h):
    """Root in (0, h] of the cubic Hermite interpolant (y0, d0) -> (y1, d1), y0 y1 <= 0."""
    lo = 0.0
    hi = h
    glo = y0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        s = mid / h
        h00 = (1 + 2 * s) * (1 - s) ** 2
        h10 = s * (1 - s) ** 2
        h01 = s * s * (3 - 2 * s)
        h11 = s * s * (s - 1)
        ym = h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1
        if (ym > 0) == (glo > 0) and ym != 0.0:
            lo = mid
            glo = ym
        else:
            hi = mid
        if hi - lo < HERMITE_TOL * h:
            break
    return hi


@nb.njit(cache=True)
def _crosses(a, b):
    """a strictly on one side of 0 and b on the other side or at 0."""
    return (a > 0 and b <= 0) or (a < 0 and b >= 0)


@nb.njit(cache=True)
def _advance(z, t, h, ua, du, c, E, npar, xk, vk, want_ext, ext_t, ext_x, n_ext,
             K, g, P, tmp, z1, zs, want_zero, ev_kind, ev_z):
    """Advance z over [t, t + h], split at the kinks (and at x' = 0 when extrema are wanted,
    at x = 0 when zero crossings are).

    Returns the new number of recorded events (ext_t / ext_x filled in place; where
    ``ev_z`` has room, also the event's kind, 1 for x' = 0 and 0 for x = 0, into
    ``ev_kind`` and the whole state with its sensitivities into ``ev_z``).
    """
    nt = c.size
    rem = h
    tt = t
    uu = ua
    splits = 0
    while True:
        _rk(z, rem, uu, du, c, E, npar, 0.0, 0.0, K, g, P, tmp, z1)
        tau = 2.0 * rem
        which = -1
        if (xk or want_zero) and _crosses(z[0], z1[0]):
            r = _hermite_root(z[0], z1[0], z[1], z1[1], rem)
            if r < tau:
                tau = r
                which = 0
        if (vk or want_ext) and _crosses(z[1], z1[1]):
            f0 = _moment(c, E, z[0], z[1], uu, 0.0, 0.0, g)[0]
            f1 = _moment(c, E, z1[0], z1[1], uu + du * rem, 0.0, 0.0, g)[0]
            r = _hermite_root(z[1], z1[1], f0, f1, rem)
            if r < tau:
                tau = r
                which = 1
        if which < 0 or splits >= 8:  # no crossing (or a pathological run of them)
            for q in range(z.size):
                z[q] = z1[q]
            return n_ext
        # the piece up to the crossing, on the side the step started from
        sxf = _sgn(z[0]) if which == 0 else 0.0
        svf = _sgn(z[1]) if which == 1 else 0.0
        for it in range(5):  # Newton on the crossing time with re-taken steps
            _rk(z, tau, uu, du, c, E, npar, sxf, svf, K, g, P, tmp, zs)
            if which == 0:
                gval = zs[0]
                slope = zs[1]
            else:
                gval = zs[1]
                slope = _moment(c, E, zs[0], zs[1], uu + du * tau, sxf, svf, g)[0]
            if slope == 0.0 or it == 4:
                break
            new = min(max(tau - gval / slope, 0.0), rem)
            if not math.isfinite(new) or abs(new - tau) <= 1e-14 * rem:
                break
            if abs(new - tau) <= EXTRAPOLATE * rem and new > 0.0:
                # the last Newton correction is tiny: move the state (and sensitivities)
                # to the crossing along z'(tau) instead of re-taking the step; the error,
                # z'' d^2 / 2, is below rounding (Newton's next correction would be too)
                d = new - tau
                f, fx, fv = _moment(c, E, zs[0], zs[1], uu + du * tau, sxf, svf, g)
                for j in range(npar):
                    sx_j = zs[2 + j]
                    sv_j = zs[2 + npar + j]
                    zs[2 + j] = sx_j + d * sv_j
                    zs[2 + npar + j] = sv_j + d * (fx * sx_j + fv * sv_j
                                                   + (g[j] if j < nt else 0.0))
                x_now = zs[0]
                zs[0] = x_now + d * zs[1]
                zs[1] = zs[1] + d * f
                tau = new
                gval = zs[which]
                break
            tau = new
        if not tau > 0.0:  # a grazing crossing Newton cannot place: take the step whole
            for q in range(z.size):
                z[q] = z1[q]
            return n_ext
        splits += 1
        scale = abs(z[which]) + abs(z1[which])
        if ((want_ext and which == 1) or (want_zero and which == 0)) and n_ext < ext_t.size:
            ext_t[n_ext] = tt + tau
            ext_x[n_ext] = zs[0]
            if n_ext < ev_z.shape[0]:
                ev_kind[n_ext] = which
                for q in range(z.size):
                    ev_z[n_ext, q] = zs[q]
            n_ext += 1
        for q in range(z.size):
            z[q] = zs[q]
        # exactly on the kink, just on the far side: the next step's stages evaluate
        # the one-sided derivatives of the side they move into
        if abs(gval) <= 1e-9 * scale:
            if which == 0:
                z[0] = math.copysign(1e-300, z[1])
            else:
                fnow = _moment(c, E, z[0], 0.0, uu + du * tau, 0.0, 0.0, g)[0]
                z[1] = math.copysign(1e-300, fnow)
        tt += tau
        uu += du * tau
        rem -= tau
        if rem <= 1e-13 * h:
            return n_ext


@nb.njit(cache=True)
def _rho(c, E, x, v, u, g):
    """Spectral radius bound of the state Jacobian [[0, 1], [F_x, F_v]]: the local frequency."""
    _, fx, fv = _moment(c, E, x, v, u, 0.0, 0.0, g)
    return 0.5 * abs(fv) + math.sqrt(abs(0.25 * fv * fv + fx))


@nb.njit(cache=True)
def _simulate(c, E, t, u, x0, v0, npar, theta, rho_floor, xk, vk, budget):
    """x, v (and d x / d theta when npar > 0) on the sample times t.

    ``budget`` > 0 caps the sub-steps of the whole run: past it the run stops
    as diverged (a trial model far stiffer than the sampling, which would
    otherwise take up to MAX_SUBSTEPS on every interval).
    """
    n = t.size
    nt = c.size
    size = 2 + 2 * npar
    z = np.zeros(size)
    z[0] = x0
    z[1] = v0
    if npar > 0:
        z[2 + nt] = 1.0  # d x / d x0
        z[2 + npar + nt + 1] = 1.0  # d v / d v0
    xs = np.full(n, np.nan)
    vs = np.full(n, np.nan)
    S = np.full((n, npar), np.nan)
    K = np.empty((12, size))
    g = np.empty(max(nt, 1))
    P = np.empty((4, _pmax(E) + 1))
    tmp = np.empty(size)
    z1 = np.empty(size)
    zs = np.empty(size)
    dummy = np.empty(0)
    no_kind = np.empty(0, dtype=np.int64)
    no_z = np.empty((0, size))
    xs[0] = z[0]
    vs[0] = z[1]
    for j in range(npar):
        S[0, j] = z[2 + j]
    diverged = False
    rho_next = _rho(c, E, z[0], z[1], u[0], g)
    used = 0
    for i in range(n - 1):
        dt = t[i + 1] - t[i]
        du = (u[i + 1] - u[i]) / dt
        rho = max(rho_next, rho_floor)
        if not math.isfinite(rho):
            diverged = True
            break
        m = min(int(math.ceil(dt * rho / theta)), MAX_SUBSTEPS) if rho * dt > theta else 1
        used += m
        if budget > 0 and used > budget:
            diverged = True
            break
        h = dt / m
        for k in range(m):
            ua = u[i] + du * k * h
            # the common case inline: a step that crosses no kink is taken as is
            rho_next = _rk(z, h, ua, du, c, E, npar, 0.0, 0.0, K, g, P, tmp, z1)
            if (xk and _crosses(z[0], z1[0])) or (vk and _crosses(z[1], z1[1])):
                _advance(z, t[i] + k * h, h, ua, du, c, E, npar, xk, vk, False,
                         dummy, dummy, 0, K, g, P, tmp, z1, zs, False, no_kind, no_z)
                rho_next = _rho(c, E, z[0], z[1], ua + du * h, g)
            else:
                for q in range(size):
                    z[q] = z1[q]
            for q in range(size):
                # flush to zero: a state or sensitivity decaying past 1e-290 (a rate damped
                # to rest with no restoring term) would run on in subnormal numbers, each
                # operation ~100x slower, and make one run take seconds
                if abs(z[q]) < TINY:
                    z[q] = 0.0
        if not (abs(z[0]) < BLOWUP and math.isfinite(z[1])):
            diverged = True
            break
        xs[i + 1] = z[0]
        vs[i + 1] = z[1]
        for j in range(npar):
            S[i + 1, j] = z[2 + j]
    return xs, vs, S, diverged


# DOP853's dense output (Hairer, Norsett & Wanner): scipy.integrate's coefficients of the
# three extra stages (rows 13-15 of the extended tableau; row 12 is the step's end, the
# next step's first stage) and of the 7th-order interpolant, written out here like _A so
# that loading the kernel does not import scipy.integrate (tests/test_dynamics.py checks
# them against scipy's). Only :func:`_simulate_dense` uses them, four stages a step.
_A_EXTRA = np.zeros((4, 16))
_A_EXTRA[0, [0, 5, 6, 7, 8, 9, 10, 11]] = _B[[0, 5, 6, 7, 8, 9, 10, 11]]
_A_EXTRA[1, [0, 6, 7, 8, 9, 10, 11, 12]] = [
    0.056167502283047954, 0.25350021021662483, -0.2462390374708025, -0.12419142326381637,
    0.15329179827876568, 0.00820105229563469, 0.007567897660545699, -0.008298]
_A_EXTRA[2, [0, 5, 6, 7, 10, 11, 12, 13]] = [
    0.03183464816350214, 0.028300909672366776, 0.053541988307438566, -0.05492374857139099,
    -0.00010834732869724932, 0.0003825710908356584, -0.00034046500868740456,
    0.1413124436746325]
_A_EXTRA[3, [0, 5, 6, 7, 8, 12, 13, 14]] = [
    -0.42889630158379194, -4.697621415361164, 7.683421196062599, 4.06898981839711,
    0.3567271874552811, -0.0013990241651590145, 2.9475147891527724, -9.15095847217987]
_C_EXTRA = np.array([1.0, 0.1, 0.2, 0.7777777777777778])
_D_DENSE = np.zeros((4, 16))
_D_DENSE[:, [0, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]] = [
    [-8.428938276109013, 0.5667149535193777, -3.0689499459498917, 2.38466765651207,
     2.117034582445028, -0.871391583777973, 2.2404374302607883, 0.6315787787694688,
     -0.08899033645133331, 18.148505520854727, -9.194632392478356, -4.436036387594894],
    [10.427508642579134, 242.28349177525817, 165.20045171727028, -374.5467547226902,
     -22.113666853125306, 7.733432668472264, -30.674084731089398, -9.332130526430229,
     15.697238121770845, -31.139403219565178, -9.35292435884448, 35.81684148639408],
    [19.985053242002433, -387.0373087493518, -189.17813819516758, 527.8081592054236,
     -11.57390253995963, 6.8812326946963, -1.0006050966910838, 0.7777137798053443,
     -2.778205752353508, -60.19669523126412, 84.32040550667716, 11.99229113618279],
    [-25.69393346270375, -154.18974869023643, -231.5293791760455, 357.6391179106141,
     93.40532418362432, -37.45832313645163, 104.0996495089623, 29.8402934266605,
     -43.53345659001114, 96.32455395918828, -39.17726167561544, -149.72683625798564]]


@nb.njit(cache=True)
def _simulate_dense(c, E, t, x0, v0, theta, rho_floor, xk, vk, budget):
    """x, v of a free run (no input, no sensitivities) on the sample times t, stepping by
    theta / rho regardless of the sampling and reading the samples off each step's
    dense output.

    A record sampled finely has many samples per step: :func:`_simulate` takes at least
    one step per sample (its accuracy at 0.15 ~1e-10 of the amplitude); here a step
    spans several samples at the events' accuracy (``theta`` 0.35: ~1e-8), for one
    third more stages a step. A step that crosses a kink (x = 0 with |x| terms, x' = 0
    with |x'| terms) is taken again sample by sample, split at the crossing by
    :func:`_advance`, so the interpolant never spans a kink.
    """
    n = t.size
    nt = c.size
    z = np.zeros(2)
    z[0] = x0
    z[1] = v0
    xs = np.full(n, np.nan)
    vs = np.full(n, np.nan)
    K = np.empty((16, 2))
    g = np.empty(max(nt, 1))
    P = np.empty((4, _pmax(E) + 1))
    tmp = np.empty(2)
    z1 = np.empty(2)
    zs = np.empty(2)
    Fd = np.empty((7, 2))
    dummy = np.empty(0)
    no_kind = np.empty(0, dtype=np.int64)
    no_z = np.empty((0, 2))
    xs[0] = z[0]
    vs[0] = z[1]
    tc = t[0]
    i = 1  # the next sample to fill
    steps = 0
    diverged = False
    while i < n:
        rho = max(_rho(c, E, z[0], z[1], 0.0, g), rho_floor, 1e-6)
        if not math.isfinite(rho):
            diverged = True
            break
        h = min(theta / rho, t[n - 1] - tc)
        if not h > 0.0:  # the last sample reached to rounding
            for k in range(i, n):
                xs[k] = z[0]
                vs[k] = z[1]
            break
        steps += 1
        if (budget > 0 and steps > budget) or steps > MAX_SUBSTEPS * n:
            diverged = True
            break
        _rk(z, h, 0.0, 0.0, c, E, 0, 0.0, 0.0, K, g, P, tmp, z1)
        t1 = tc + h
        if (xk and _crosses(z[0], z1[0])) or (vk and _crosses(z[1], z1[1])):
            # a kink inside: sample by sample, each split at its crossing
            last = tc
            while i < n and t[i] <= t1:
                _advance(z, last, t[i] - last, 0.0, 0.0, c, E, 0, xk, vk, False, dummy,
                         dummy, 0, K, g, P, tmp, z1, zs, False, no_kind, no_z)
                last = t[i]
                xs[i] = z[0]
                vs[i] = z[1]
                i += 1
            if last < t1:
                _advance(z, last, t1 - last, 0.0, 0.0, c, E, 0, xk, vk, False, dummy,
                         dummy, 0, K, g, P, tmp, z1, zs, False, no_kind, no_z)
        else:
            # the extended stages: K[12] = f(t + h, z1), then rows 13-15
            K[12, 0] = z1[1]
            K[12, 1] = _moment(c, E, z1[0], z1[1], 0.0, 0.0, 0.0, g)[0]
            for s in range(13, 16):
                for q in range(2):
                    acc = 0.0
                    for j in range(s):
                        acc += _A_EXTRA[s - 12, j] * K[j, q]
                    tmp[q] = z[q] + h * acc
                K[s, 0] = tmp[1]
                K[s, 1] = _moment(c, E, tmp[0], tmp[1], 0.0, 0.0, 0.0, g)[0]
            for q in range(2):
                dz = z1[q] - z[q]
                Fd[0, q] = dz
                Fd[1, q] = h * K[0, q] - dz
                Fd[2, q] = 2.0 * dz - h * (K[12, q] + K[0, q])
                for r in range(4):
                    acc = 0.0
                    for j in range(16):
                        acc += _D_DENSE[r, j] * K[j, q]
                    Fd[3 + r, q] = h * acc
            while i < n and t[i] <= t1:
                s_ = (t[i] - tc) / h
                for q in range(2):
                    y = 0.0
                    for r in range(7):  # scipy's Dop853DenseOutput, Horner-like
                        y += Fd[6 - r, q]
                        if r % 2 == 0:
                            y *= s_
                        else:
                            y *= 1.0 - s_
                    if q == 0:
                        xs[i] = z[0] + y
                    else:
                        vs[i] = z[1] + y
                i += 1
            z[0] = z1[0]
            z[1] = z1[1]
        tc = t1
        for q in range(2):
            if abs(z[q]) < TINY:
                z[q] = 0.0
        if not (abs(z[0]) < BLOWUP and math.isfinite(z[1])):
            diverged = True
            break
    return xs, vs, diverged


@nb.njit(cache=True)
def _extrema(c, E, x0, v0, t0, t1, theta, rho_floor, xk, vk, stop_abs, ext_t, ext_x,
             max_steps):
    """Free run from (x0, v0) at t0 to t1 recording every x' = 0 crossing (an extremum of x).

    Stops early when |x| > stop_abs (status 1), the arrays are full (status 2) or
    after ``max_steps`` steps when it is > 0 (status 3: a model too stiff to follow).
    :func:`_free_run` without sensitivities or zero crossings.
    """
    return _free_run(c, E, x0, v0, t0, t1, theta, rho_floor, xk, vk, stop_abs, 0, False,
                     ext_t, ext_x, np.empty(0, dtype=np.int64), np.empty((0, 2)), max_steps)


@nb.njit(cache=True)
def _events(c, E, x0, v0, t0, t1, theta, rho_floor, xk, vk, stop_abs, npar, ev_t, ev_x,
            ev_kind, ev_z, max_steps):
    """Free run from (x0, v0) at t0 recording every x' = 0 and x = 0 crossing in turn.

    The event finder of B–T's exact map: like :func:`_extrema`, but the zero crossings
    are events too and, with ``npar`` > 0, the sensitivities d(x, v) / d theta (theta
    = (D_1..D_n, x0, v0)) are integrated alongside and kept with each event in
    ``ev_z`` (the state vector z = (x, v, s_x, s_v) at the event). Stops when |x| >
    stop_abs (status 1), the arrays are full (status 2: the asked-for events) or
    after ``max_steps`` steps when > 0 (status 3).
    """
    n_ev, _, _, t, status = _free_run(c, E, x0, v0, t0, t1, theta, rho_floor, xk, vk,
                                      stop_abs, npar, True, ev_t, ev_x, ev_kind, ev_z,
                                      max_steps)
    return n_ev, t, status


@nb.njit(cache=True)
def _free_run(c, E, x0, v0, t0, t1, theta, rho_floor, xk, vk, stop_abs, npar, want_zero,
              ev_t, ev_x, ev_kind, ev_z, max_steps):
    """The one free-run event loop of :func:`_extrema` and :func:`_events`: steps of
    theta / rho from (x0, v0) at t0 to t1, every x' = 0 crossing (and x = 0 with
    ``want_zero``) recorded by :func:`_advance`, the sensitivities integrated alongside
    when ``npar`` > 0 (``ev_kind`` / ``ev_z`` as :func:`_advance` fills them: pass empty
    arrays for none). Returns (events, x, x', t reached, status), status as
    :func:`_events` says.
    """
    nt = c.size
    size = 2 + 2 * npar
    z = np.zeros(size)
    z[0] = x0
    z[1] = v0
    if npar > 0:
        z[2 + nt] = 1.0  # d x / d x0
        z[2 + npar + nt + 1] = 1.0  # d v / d v0
    K = np.empty((12, size))
    g = np.empty(max(nt, 1))
    P = np.empty((4, _pmax(E) + 1))
    tmp = np.empty(size)
    z1 = np.empty(size)
    zs = np.empty(size)
    t = t0
    n_ev = 0
    status = 0
    steps = 0
    while t < t1:
        steps += 1
        if max_steps > 0 and steps > max_steps:
            status = 3
            break
        rho = max(_rho(c, E, z[0], z[1], 0.0, g), rho_floor, 1e-6)
        h = min(theta / rho, t1 - t)
        n_ev = _advance(z, t, h, 0.0, 0.0, c, E, npar, xk, vk, True, ev_t, ev_x, n_ev,
                        K, g, P, tmp, z1, zs, want_zero, ev_kind, ev_z)
        t += h
        # sensitivities flushed to zero as _simulate does (no subnormal arithmetic); not
        # the state, whose +-1e-300 just past a kink tells the next step its side
        for q in range(2, size):
            if abs(z[q]) < TINY:
                z[q] = 0.0
        if not abs(z[0]) <= stop_abs:
            status = 1
            break
        if n_ev >= ev_t.size:
            status = 2
            break
    return n_ev, z[0], z[1], t, status


@nb.njit(cache=True)
def _rhs_many(c, E, x, v, u, out):
    g = np.empty(max(c.size, 1))
    for i in range(x.size):
        f, fx, fv = _moment(c, E, x[i], v[i], u[i], 0.0, 0.0, g)
        out[i, 0] = f
        out[i, 1] = fx
        out[i, 2] = fv
