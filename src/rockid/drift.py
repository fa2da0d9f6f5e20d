"""Drift of a single free run's residuals: process noise the standard errors do not know.

``bt`` (exact map) and ``oe`` fit ONE deterministic free run of the model to the
whole record; their standard errors hold the sensor noise only. A record driven
by process noise (chi'' = F + w) random-walks away from every deterministic
trajectory: its phase and amplitude wander, the fit absorbs part of the
wander into biased coefficients, and the standard errors do not know (the
process study: bt trusted 5-6/20 records at L = 0.03 with SE/spread
0.04-0.25; oe 20/20 with SE/spread 0.24 on D1).

The test (one home for both estimators)
    Under a right model and sensor noise only, a whitened residual sequence r of
    a Gauss-Newton fit is r = (I - H) e, e ~ N(0, kappa^2 I), H the hat matrix
    of the whitened Jacobian J, kappa the noise scale (unknown: coloured noise
    or a wrong noise level change it). Take K low-frequency cosines (DCT-II,
    k = 0 .. K-1) over the sequence index of each group of residuals (bt: each
    feature kind; oe: each demodulated component), remove their projection on
    span(J) (what the fit can absorb) and orthonormalise: Q (rank q). Q lies in
    the range of I - H, so Q^T r = Q^T e exactly, and the rest of r (the
    residual outside span(J) and span(Q), n - p - q dimensions) is independent
    of it. The ratio of the low-frequency power to the rest,

        F = (||Q^T r||^2 / q) / (||r - Q Q^T r||^2 / (n - p - q)) ~ F(q, n - p - q),

    needs no noise level (kappa cancels). A random walk in the phase or
    amplitude puts its variance into the lowest modes (a walk's k-th cosine
    carries ~1/k^2 of it) and makes F large. Noise correlated over a few
    samples, or heavy-tailed (outliers in the samples), has its variance at
    every frequency, so it raises both powers alike; each low mode is a sum of
    all the residuals, near normal whatever their tails. (A first version set
    kappa from the residuals' robust local scatter and compared ||Q^T r||^2 /
    kappa^2 with chi^2(q): outliers of 0.2 rad (1 %) made the residuals' tails
    heavier than their median scatter says, and 4 of 13 trusted records read
    as drift; the ratio refuses none.)

Signed features
    An amplitude drift moves a maximum up and the next minimum down: in a
    sequence of signed values (bt's extremum values and crossing slopes) it
    alternates. The cosines of those groups are multiplied by the features'
    signs (``signs``), so the drift is smooth again. Without it the process
    records bt still trusted were the ones the test missed: their value
    residuals had lag-1 autocorrelation -0.6 (times +0.6), low modes and the
    rest both ~40-60x the white level.

Measured (``benchmarks/drift.py``, 20 seeds a cell, level :data:`DRIFT_LEVEL`)
    Power, delta80 with the process study's forcing (+ 0.005 rad sensor noise),
    L = 0.03 and 0.1, white and low-pass 0.1 s: bt trusted 5, 6, 3, 2 of 20
    before (SE/spread 0.04-0.25), 0 after; oe 20, 20, 10, 10 before, 0 after;
    the largest p over those 80 records 2e-6 (bt) and 7e-4 (oe), medians
    1e-18 to 1e-28 (bt) and 1e-11 to 1e-15 (oe). K = 6 modes: on bt's
    records of three of these cells K = 4-8 caught all, K = 2-3 left 1-2 trusted per
    cell. False
    alarms, sensor noise only (delta80 growth and decay at 0.001, 0.01, 0.05
    rad, AR(1) phi 0.9, 1 % outliers of 0.2 rad, trim 0.1 rad, nem25,
    vanderpol, rayleigh, duffing, elzebda25_abs at 0.01 rad): bt refused 0
    of 272 trusted results [0-1.4 %], oe 1 of 277 [0.1-2.0 %] (vanderpol, p =
    6e-4: the nominal 0.1 % rate); process level 0, 20/20 trusted by both,
    median p 0.5-0.6. Cost: 0.7 ms on bt's 194 features, 0.4 ms on oe's
    3001 samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DriftTest", "drift_test", "demodulated_drift", "DRIFT_MODES", "DRIFT_LEVEL",
           "drift_message"]

#: cosines per group (k = 0 .. DRIFT_MODES - 1)
DRIFT_MODES = 6
#: the test's level: untrusted below this p-value
DRIFT_LEVEL = 1e-3


@dataclass
class DriftTest:
    """The drift statistic of one residual sequence.

    ``F`` ~ F(``dof``, ``dof_rest``) under sensor noise alone, ``p`` its upper tail;
    ``scale`` the residuals' rms outside the fit and the low modes (1: the
    whitening's noise level); ``shares``: each group's low-mode power in units of
    that scale's square and its dof (group name -> (power, dof)), to say what drifts.
    """

    F: float
    dof: int
    dof_rest: int
    p: float
    scale: float
    shares: dict[str, tuple[float, int]]

    def as_dict(self) -> dict[str, object]:
        return {"F": self.F, "dof": self.dof, "dof_rest": self.dof_rest, "p": self.p,
                "scale": self.scale,
                "groups": {k: {"power": v[0], "dof": v[1]} for k, v in self.shares.items()}}

    @property
    def drifts(self) -> bool:
        return self.p < DRIFT_LEVEL

    def worst(self) -> str:
        """The group whose low-mode power stands out most over its dof."""
        return max(self.shares, key=lambda g: self.shares[g][0] / max(self.shares[g][1], 1))


def _cosines(n: int, modes: int) -> np.ndarray:
    """(n, min(modes, n)) DCT-II cosines over the index 0 .. n - 1, unit norm."""
    k = np.arange(min(modes, n))
    C = np.cos(math.pi * np.outer(np.arange(n) + 0.5, k) / n)
    return C / np.linalg.norm(C, axis=0)


def drift_test(resid: np.ndarray, jac: np.ndarray, groups: np.ndarray,
               names: dict[int, str], signs: np.ndarray | None = None,
               modes: int = DRIFT_MODES) -> DriftTest | None:
    """The low-frequency power of r over the rest, against F (the module docstring).

    ``resid``: the whitened residuals (equal variances, of any common scale); ``jac``: their
    whitened Jacobian at the solution (rows as ``resid``); ``groups``: an integer
    label per residual (each group's cosines run over its own residuals in
    order); ``names``: label -> a name for the reason; ``signs``: +-1 per residual
    multiplying the cosines (a signed feature whose sign alternates, an extremum's
    value, reads an amplitude drift as an alternating sequence: the signs make it
    smooth again). None when no direction
    is left outside span(J), or too few residuals beyond it.
    """
    r = np.asarray(resid, float)
    J = np.asarray(jac, float)
    if r.size == 0 or not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
        return None
    # an orthonormal basis of span(J) (rank-revealing: dead columns drop out)
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    U = U[:, s > s[0] * 1e-10] if s.size and s[0] > 0 else U[:, :0]
    blocks, labels = [], []
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        C = np.zeros((r.size, min(modes, idx.size)))
        C[idx] = _cosines(idx.size, modes)
        if signs is not None:
            C[idx] *= np.asarray(signs, float)[idx, None]
        blocks.append(C)
        labels += [int(g)] * C.shape[1]
    if not blocks:
        return None
    B = np.hstack(blocks)
    B = B - U @ (U.T @ B)  # what the fit cannot absorb
    Qb, sb, _ = np.linalg.svd(B, full_matrices=False)
    keep = sb > 1e-6
    Q = Qb[:, keep]
    if Q.shape[1] == 0:
        return None
    z = Q.T @ r
    q = int(Q.shape[1])
    rest = r - U @ (U.T @ r) - Q @ z  # r is orthogonal to span(J) at the solution already
    dof_rest = r.size - U.shape[1] - q
    if dof_rest < 10:
        return None
    var = float(rest @ rest) / dof_rest
    if not var > 0:
        return None
    F = float(z @ z) / q / var
    from scipy.special import fdtrc

    p = float(fdtrc(q, dof_rest, F))
    # each group's share: the same statistic on its own cosines alone
    shares: dict[str, tuple[float, int]] = {}
    lab = np.asarray(labels)
    for g in np.unique(lab):
        Bg = B[:, lab == g]
        Qg, sg, _ = np.linalg.svd(Bg, full_matrices=False)
        Qg = Qg[:, sg > 1e-6]
        zg = Qg.T @ r
        shares[names.get(int(g), str(g))] = (float(zg @ zg) / var, int(Qg.shape[1]))
    return DriftTest(F, q, dof_rest, p, math.sqrt(var), shares)


def drift_message(method: str, test: DriftTest) -> str:
    """The one-line reason of a drift refusal."""
    g = test.worst()
    tg, dg = test.shares[g]
    return (f"{method}: the residuals of the single free run drift (the {g} wanders: "
            f"low-frequency power {test.F:.3g}x the rest's on {test.dof} modes, F-test p = "
            f"{test.p:.2g}; the {g} alone {tg / max(dg, 1):.3g}x on {dg}): process noise or "
            "a slowly varying condition (a term the model lacks does this too: see the "
            "adequacy verdict); the standard errors assume measurement noise only: use fem")


#: the demodulated components of a sample residual (:func:`demodulated_drift`)
_COMPONENTS = {0: "amplitude", 1: "phase"}


def _demodulate(resid: np.ndarray, S: np.ndarray, x_model: np.ndarray, v_model: np.ndarray,
                half: int) -> np.ndarray | None:
    """(2k, 1 + p): per half-cycle window the whitened (amplitude, phase) pair of the
    residual (column 0) and of each column of S, windows in turn; None where a window
    holds no oscillation or the record fewer than 8 windows."""
    from .estimators.btmap import local_solution_fit

    n = resid.size
    k = n // max(int(half), 2)
    if k < 8:
        return None
    w = n // k
    sl = slice(0, k * w)
    bx = x_model[sl].reshape(k, w)
    bv = v_model[sl].reshape(k, w)
    d = np.column_stack([resid, S])[sl].reshape(k, w, 1 + S.shape[1])
    alpha, beta, (a11, a12, a22, det) = local_solution_fit(bx, bv, d)
    if not np.all(det > 1e-12 * a11 * a22):
        return None
    # L^T (alpha, beta), B^T B = L L^T: the projections on x / |x| and on the part of x'
    # orthogonal to x, normalised
    w1 = (a11[:, None] * alpha + a12[:, None] * beta) / np.sqrt(a11)[:, None]
    w2 = np.sqrt(det / a11)[:, None] * beta
    seq = np.empty((2 * k, d.shape[2]))
    seq[0::2] = w1
    seq[1::2] = w2
    return seq if np.all(np.isfinite(seq)) else None


def demodulated_drift(resid, S, x_model, v_model, half, labels=None) -> DriftTest | None:
    """The drift test of a residual on the samples (``oe``), demodulated per half-cycle.

    The record is tiled into windows of ``half`` samples (a half-period); in each,
    the residual is fitted by alpha x_model + beta x'_model (the local solution's
    amplitude and time shift, :func:`rockid.estimators.btmap.local_solution_fit`,
    the same local fit as the exact map's features). With white sensor noise sigma
    the pair has covariance sigma^2 (B^T B)^-1; whitened by the Cholesky factor of
    B^T B, it is the residual's projection on an orthonormal basis of the window's
    (x, x'), so the stacked sequence is N(0, sigma^2 I) before the fit. The same
    windowed fit of each column of the sensitivity matrix ``S`` gives G, what the
    fit absorbs of that sequence; the rest of the residual's projection is outside
    span(G) exactly, so :func:`drift_test` on it has its F null distribution.

    Several records fitted jointly: each argument a list (one entry a record, the
    residuals weighted to a common noise scale, S the rows of the joint weighted
    Jacobian), ``labels`` their names; each record's amplitude and phase are
    groups of their own. None where a record gives no sequence.
    """
    if labels is None:
        resid, S, x_model, v_model, half = [resid], [S], [x_model], [v_model], [half]
    seqs, groups, names = [], [], {}
    for k, args in enumerate(zip(resid, S, x_model, v_model, half)):
        seq = _demodulate(*args)
        if seq is None:
            return None
        seqs.append(seq)
        groups.append(np.tile([2 * k, 2 * k + 1], seq.shape[0] // 2))
        for j, comp in _COMPONENTS.items():
            names[2 * k + j] = comp if labels is None else f"{labels[k]} {comp}"
    seq = np.vstack(seqs)
    return drift_test(seq[:, 0], seq[:, 1:], np.concatenate(groups), names)
