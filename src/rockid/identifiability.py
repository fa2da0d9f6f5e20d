"""The one identifiability rule: conditioning, correlation, the identified combination.

Every estimator and selection judge whether the terms can be told apart on a
record here, with these thresholds (each estimator words its own message):

:data:`CONDITION_LIMIT` = 1e8
    the condition number of the column-scaled regressor matrix (each column
    divided by its norm, so units do not count). Least squares loses about
    log10(condition) digits: beyond 1e8 half of double precision is gone and
    a relative error of 1e-8 in the data (far below any measurement) moves
    the coefficients by O(1); some terms are then confounded.
:data:`CORRELATION_LIMIT` = 0.999
    the largest correlation between two coefficient estimates (or, when
    screening candidate columns before a fit, between two scaled columns: for
    two columns the estimate correlation is minus their cosine). |r| > 0.999
    is a variance inflation 1 / (1 - r^2) above 500: each of the two terms is
    known about 22 times worse than it would be alone, and the pair only as
    one combination. Equation error, output error and selection use it.
:data:`SEPARABLE_LIMIT` = 0.9995
    the same test for ftr, whose weighted frequency-domain covariance is close
    to the Cramér–Rao bound: variance inflation above 1000. It reports the
    combination the record does determine instead of the two terms (a record
    without a growth or decay transient holds one amplitude, where chidot and
    chidot*|chi| act alike: the describing function of chidot*|chi| at
    amplitude A is (4 / 3 pi) A chidot). The two limits are kept as each method
    was calibrated (the bench's failure counts depend on them); one value for
    both would change ftr's or ee/oe's trusted verdicts on the bench.

:func:`combination` gives the identified combination D_i + beta D_j with
beta = -cov_ij / cov_jj: the linear combination uncorrelated with D_j, hence
the one the data determine when D_i and D_j cannot be separated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["CONDITION_LIMIT", "CORRELATION_LIMIT", "DEGENERATE_CORRELATION", "SEPARABLE_LIMIT",
           "Identifiability",
           "one_amplitude", "ONE_AMPLITUDE_SPREAD",
           "assess", "combination", "condition_number", "correlation_matrix", "screen_columns"]

CONDITION_LIMIT = 1e8
CORRELATION_LIMIT = 0.999
SEPARABLE_LIMIT = 0.9995
#: selection's screen: two candidate columns whose cosine exceeds this are numerically one
#: column (variance inflation 1 / (1 - r^2) above 5e9: the least-squares solution has no
#: digits left to split them). Anything less collinear goes to the F-tests, which judge
#: it with the record's own noise; a fixed 0.999 set aside true terms of records whose
#: growth transient separates them (Eq. 33 at 40-55 s: chidot*|chi| vs chidot, 0.9996)
DEGENERATE_CORRELATION = 1.0 - 1e-10
#: a column whose norm is below this share of the largest is identically zero
#: (an even term's first harmonic in the B–T regression is exactly 0 up to rounding)
ZERO_COLUMN = 1e-12


def condition_number(X: np.ndarray) -> float:
    """Condition number of X with unit-norm columns; inf when a column is zero."""
    X = np.asarray(X, dtype=float)
    norms = np.linalg.norm(X, axis=0)
    if np.any(norms == 0):
        return math.inf
    s = np.linalg.svd(X / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def correlation_matrix(cov: np.ndarray) -> np.ndarray:
    """Correlations of the estimates from their covariance, with a zero diagonal."""
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    np.fill_diagonal(corr, 0.0)
    return corr


def combination(coef: np.ndarray, cov: np.ndarray, names: list[str] | tuple[str, ...],
                i: int, j: int) -> dict[str, Any]:
    """The combination D_i + beta D_j the record determines, its value and standard error.

    For the pair chidot, chidot*|chi| also the amplitude at which the
    describing function of chidot*|chi| ((4 / 3 pi) A) makes them one term.
    """
    beta = -cov[i, j] / cov[j, j]
    value = coef[i] + beta * coef[j]
    var = cov[i, i] + 2 * beta * cov[i, j] + beta**2 * cov[j, j]
    combo: dict[str, Any] = {"expression": f"{names[i]} + {beta:.6g} * {names[j]}",
                             "value": float(value), "std_error": float(math.sqrt(max(var, 0.0)))}
    if {names[i], names[j]} == {"chidot", "chidot*|chi|"}:
        b = beta if names[i] == "chidot" else 1 / beta
        combo["equivalent_amplitude"] = float(b * 3 * math.pi / 4)
    return combo


@dataclass(frozen=True)
class Identifiability:
    """The verdict on one fit: the worst pair, its correlation, the conditioning.

    ``pair`` is None for fewer than two terms; ``condition`` is nan when no
    regressor matrix was given; ``combination`` is set when the pair is
    confounded and the coefficients were given.
    """

    names: tuple[str, ...]
    condition: float
    correlation: float
    pair: tuple[int, int] | None
    confounded: bool
    combination: dict[str, Any] | None = None

    @property
    def pair_names(self) -> tuple[str, str] | None:
        return None if self.pair is None else (self.names[self.pair[0]], self.names[self.pair[1]])

    def warning(self, method: str, where: str = "this record") -> str | None:
        """The warning of a confounded pair (None when not confounded), one wording for
        every estimator that judges its covariance: ``"oe: chi and chi^3 are confounded
        on this record (correlation +0.9991)"``."""
        if not self.confounded or self.pair is None:
            return None
        a, b = self.pair_names
        return (f"{method}: {a} and {b} are confounded on {where} (correlation "
                f"{self.correlation:+.4f})")

    def max_correlation(self) -> dict[str, Any] | None:
        """The diagnostics entry ``max_correlation``: the pair and the value."""
        if self.pair is None:
            return None
        return {"terms": list(self.pair_names), "value": self.correlation}


def assess(names: list[str] | tuple[str, ...], *, cov: np.ndarray | None = None,
           X: np.ndarray | None = None, coef: np.ndarray | None = None,
           correlation_limit: float = CORRELATION_LIMIT,
           condition_limit: float = CONDITION_LIMIT) -> Identifiability:
    """Judge the terms ``names``: the largest estimate correlation (from ``cov``) beyond
    ``correlation_limit``, or the conditioning of ``X`` beyond ``condition_limit``."""
    names = tuple(names)
    cond = condition_number(X) if X is not None else math.nan
    pair = None
    r = 0.0
    if cov is not None and len(names) > 1:
        corr = correlation_matrix(np.asarray(cov, dtype=float))
        i, j = np.unravel_index(np.argmax(np.abs(corr)), corr.shape)
        pair, r = (int(i), int(j)), float(corr[i, j])
    confounded = abs(r) > correlation_limit or (X is not None and cond > condition_limit)
    combo = None
    if confounded and pair is not None and coef is not None and abs(r) > correlation_limit:
        combo = combination(np.asarray(coef, dtype=float), np.asarray(cov, dtype=float),
                            names, *pair)
    return Identifiability(names, cond, r, pair, bool(confounded), combo)


def screen_columns(X: np.ndarray, names: list[str], collinear: float = CORRELATION_LIMIT
                   ) -> tuple[list[int], list[dict[str, Any]]]:
    """Indices of usable columns, and the ones set aside with the reason.

    A column is set aside when it is identically zero or when its cosine with
    an earlier usable column exceeds ``collinear`` (the estimate correlation
    the pair would have, up to sign).
    """
    norms = np.linalg.norm(X, axis=0)
    scale = float(np.max(norms)) if norms.size else 1.0
    keep: list[int] = []
    aside: list[dict[str, Any]] = []
    for j, name in enumerate(names):
        if norms[j] <= ZERO_COLUMN * scale:
            aside.append({"term": name, "reason": "identically zero regressor (no first "
                          "harmonic in this regression)"})
            continue
        u = X[:, j] / norms[j]
        for k in keep:
            c = float(u @ (X[:, k] / norms[k]))
            if abs(c) > collinear:
                aside.append({"term": name, "reason": f"confounded with {names[k]} "
                              f"(correlation {c:+.6f})", "confounded_with": names[k],
                              "correlation": c})
                break
        else:
            keep.append(j)
    return keep, aside


#: a record whose envelope varies by less than this share of its amplitude holds "one
#: amplitude" (a limit cycle without transient)
ONE_AMPLITUDE_SPREAD = 0.05


def one_amplitude(names: list[str] | tuple[str, ...], terms, extrema, trim: float
                  ) -> str | None:
    """The reason the terms cannot be told apart on a record of one amplitude, or None.

    On a near-sinusoidal motion of one amplitude A every odd term acts through its
    describing function: the stiffness-like ones (even power of chidot: chi, chi^3,
    chi*chidot^2, chi*|chi|) only as one in-phase sum, the damping-like ones (odd
    power of chidot) only as one quadrature sum. The harmonics separate them in
    principle, but a weakly nonlinear cycle's harmonics sit near the noise: on the
    nondimensional Nayfeh-Elzebda-Mook model's cycle ftr returned chi*chidot^2 250 %
    off with every correlation below 0.9995. So two terms of one kind on a record
    whose envelope (the extrema's distance from the trim) varies by less than
    :data:`ONE_AMPLITUDE_SPREAD` are not identifiable.
    """
    odd = [t for t in terms if t.is_odd]
    stiff = [t.name for t in odd if t.q % 2 == 0]
    damp = [t.name for t in odd if t.q % 2 == 1]
    same = stiff if len(stiff) > 1 else damp if len(damp) > 1 else None
    if same is None or extrema is None or extrema.n < 4:
        return None
    amp = np.abs(np.asarray(extrema.x, dtype=float) - trim)
    # the envelope's range from means over fifths of the record: the noise on single
    # extrema averages out, a growth or decay does not
    parts = [float(np.mean(p)) for p in np.array_split(amp, 5) if p.size]
    mid = float(np.median(amp))
    spread = (max(parts) - min(parts)) / mid if mid > 0 else math.inf
    if spread >= ONE_AMPLITUDE_SPREAD:
        return None
    return (f"{', '.join(same)} act alike on this record: its envelope varies by only "
            f"{100 * spread:.1f} % (one amplitude), where they are seen only as "
            "one describing-function sum; record a growth or decay transient, or keep "
            "one of them")
