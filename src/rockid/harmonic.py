"""First-harmonic balance (describing function) of a RollModel.

For x = m + a cos(th), x' = -a w sin(th) the model's moment F is projected on
1, cos th, sin th by Gauss–Legendre quadrature on the pieces between its kinks
(th = 0, pi where x' changes sign; cos th = -m/a where x does), so the |.|
terms are integrated to rounding. A periodic orbit to first order has

    <F> = 0,   (1/pi)∫F cos = -a w^2,   (1/pi)∫F sin = 0,

i.e. zero mean moment, stiffness w^2 and zero net equivalent damping
c(a) = -(1/pi)∫F sin / (a w). For Eq. (33) this is the averaged amplitude
a = 3 pi D2 / (4 |D3|).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError

if TYPE_CHECKING:
    from .model import LimitCycle, RollModel

_X, _W = np.polynomial.legendre.leggauss(24)


def project(model: RollModel, m: float, a: float, w: float) -> tuple[float, float, float]:
    """(<F>, (1/pi)∫F cos, (1/pi)∫F sin) over one cycle of x = m + a cos, x' = -a w sin."""
    cuts = [0.0, math.pi, 2 * math.pi]
    if a > abs(m):
        c = math.acos(-m / a)
        cuts += [c, 2 * math.pi - c]
    cuts = sorted(cuts)
    e0 = ec = es = 0.0
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        if hi - lo < 1e-15:
            continue
        th = 0.5 * (hi - lo) * _X + 0.5 * (hi + lo)
        x = m + a * np.cos(th)
        f = model.moment(x + model.trim, -a * w * np.sin(th))
        wt = 0.5 * (hi - lo) * _W
        e0 += np.sum(wt * f)
        ec += np.sum(wt * f * np.cos(th))
        es += np.sum(wt * f * np.sin(th))
    return e0 / (2 * math.pi), ec / math.pi, es / math.pi


def equivalent(model: RollModel, a: float, guess: tuple[float, float] | None = None,
               symmetric: bool | None = None) -> tuple[float, float, float] | None:
    """(m, w, c) at amplitude a: mean and frequency that balance F; c the net damping.

    None where no oscillation exists at this amplitude (negative stiffness).
    """
    from scipy.optimize import root

    if symmetric is None:
        symmetric = all(t.is_odd for t in model.terms)
    w0 = guess[1] if guess else math.sqrt(max(-model.coef("chi"), 1e-6))
    m0 = guess[0] if guess else 0.0
    if symmetric:
        w = w0
        for _ in range(60):  # w^2 = -Nc / a, w enters only through chidot powers
            _, nc, _ = project(model, 0.0, a, w)
            w2 = -nc / a
            if w2 <= 0:
                return None
            w_new = math.sqrt(w2)
            if abs(w_new - w) < 1e-13 * w_new:
                w = w_new
                break
            w = w_new
        m = 0.0
    else:
        def eqs(z: np.ndarray) -> list[float]:
            e0, nc, _ = project(model, z[0], a, abs(z[1]))
            return [e0, nc / a + z[1] ** 2]

        sol = root(eqs, [m0, w0], method="hybr", options={"xtol": 1e-12})
        if not sol.success:
            return None
        m, w = float(sol.x[0]), abs(float(sol.x[1]))
        if w < 1e-9:
            return None
    _, _, ns = project(model, m, a, w)
    return m, w, -ns / (a * w)


def balance(model: RollModel, a_max: float = 3.0, n_grid: int = 120) -> list[LimitCycle]:
    """All harmonic-balance limit cycles with 1e-4 < a < a_max, smallest first."""
    from scipy.optimize import brentq

    from .model import LimitCycle

    if model.needs_input:
        raise InputError("a forced model (input term u) has no free limit cycle")
    symmetric = all(t.is_odd for t in model.terms)
    grid = np.geomspace(1e-4, a_max, n_grid)
    vals: list[tuple[float, float, float, float] | None] = []
    guess = None
    for a in grid:
        eq = equivalent(model, float(a), guess, symmetric)
        vals.append(None if eq is None else (float(a), *eq))
        guess = None if eq is None else (eq[0], eq[1])
    out: list[LimitCycle] = []
    for left, right in zip(vals[:-1], vals[1:]):
        if left is None or right is None or np.sign(left[3]) == np.sign(right[3]):
            continue
        g = (left[1], left[2])

        def damping(a: float, g: tuple[float, float] = g) -> float:
            eq = equivalent(model, a, g, symmetric)
            return math.nan if eq is None else eq[2]

        try:
            a_star = brentq(damping, left[0], right[0], xtol=1e-14, rtol=1e-13)
        except ValueError:
            continue
        m, w, _ = equivalent(model, a_star, g, symmetric)
        stable = left[3] > 0 > right[3]  # damping falls through zero: amplitude attracts
        out.append(LimitCycle(amplitude=float(a_star), omega=float(w),
                              mean=float(m + model.trim), stable=bool(stable),
                              method="harmonic"))
    return out
