"""Fourier-transform regression (frequency-domain equation error), weighted.

Finite Fourier transforms at the record's own frequencies w_k = 2 pi k / T
(T = t_end - t_0) make integration by parts exact for a record that does not
start and end at the same state:

    -w^2 X(w) = sum_k D_k T_k(w) + c0 + c1 (j w),

with T_k = X for chi, j w X for chidot (no time derivative needed), U for u,
and the transform of the term evaluated in time for nonlinear terms (on a
Savitzky–Golay-smoothed state, so noise inside |chi| does not bias them). c0, c1
are real unknowns that absorb the record's ends. The equations are taken in
bands of +-``band`` rad/s around the odd harmonics of the fundamental (found
from the data), real and imaginary parts stacked.

The transforms use trapezoid weights with 4th-order end corrections
(3/8, 7/6, 23/24 at each end): the plain trapezoid leaves a bias of ~0.04 %
on D2, D3 (findings §6).

Weighting each frequency by 1 / (|-w^2 - D_chi - j w D_chidot|^2 S(w)) at the
current estimate (refitted ``iterations`` times) makes this close to a
frequency-domain output error; S(w) is the residual noise spectrum per band
when the noise is coloured (``noise="auto"`` decides from the data).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import IdentifiabilityError, InputError, RecordError
from ..identifiability import SEPARABLE_LIMIT, assess
from ..prepare import PreparedRecord, needs_joint_trim, profile_trim
from ..terms import Term, parse_term
from .base import Estimator, Identification, JointPart, Regression

__all__ = ["FourierRegression", "end_corrected_weights"]

_CHI = parse_term("chi")
_CHIDOT = parse_term("chidot")


def end_corrected_weights(n: int) -> np.ndarray:
    """Trapezoid weights with 4th-order (Gregory-type) end corrections, per unit step."""
    w = np.ones(n)
    if n >= 8:
        w[:3] = w[-3:][::-1] = (3 / 8, 7 / 6, 23 / 24)
    else:
        w[0] = w[-1] = 0.5
    return w


#: default half-width of a band as a share of the fundamental: Eq. (33)'s 1.5 rad/s at
#: its 5.16 rad/s, the width the method was calibrated with, made scale-free
BAND_SHARE = 0.29


#: floor of |H| in the weights 1/|H|, as a share of omega0^2 (H = -w^2 - D1 - j w D2 has
#: the units of chi'' / chi: a fixed floor would not scale with the record's time unit)
H_FLOOR = 1e-6
class FourierRegression(Estimator):
    """Weighted Fourier-transform regression (``ftr``).

    Parameters
    ----------
    terms : model terms (``u`` allowed; the constant ``1`` has no transform at
        w > 0 and is refused).
    harmonics : odd harmonics whose bands enter the fit.
    band : half-width of each band, rad/s; default (None) :data:`BAND_SHARE` of the
        record's fundamental, so the bands scale with the record's time unit (a fixed
        1.5 rad/s covered the whole spectrum of a model in nondimensional time, whose
        fundamental is 0.1, and its noise-only bins biased chi towards -w^2).
    weighting : ``True`` (iterated output-error-like weights) or ``False``.
    iterations : refits with updated weights.
    noise : ``white``, ``coloured`` (per-band residual spectrum) or ``auto``.
    trim : as the other estimators.
    """

    name = "ftr"
    bias_check = True  # the method's bias at its estimate, by refits (noisebias)
    simex = True  # terms on the measured state: errors in variables

    def __init__(self, terms: str | tuple[Term, ...] = "chi,chidot,chidot*|chi|",
                 harmonics: tuple[int, ...] = (1, 3, 5), band: float | None = None,
                 weighting: bool = True, iterations: int = 3, noise: str = "auto",
                 trim: str | float = "auto") -> None:
        self.terms = terms
        self.harmonics = harmonics
        self.band = band
        self.weighting = weighting
        self.iterations = iterations
        self.noise = noise
        self.trim = trim

    def _preload(self) -> None:
        import scipy.interpolate  # noqa: F401  (the trim's splines)

    def check_settings(self, terms: tuple[Term, ...]) -> None:
        super().check_settings(terms)
        if self.band is not None and not (isinstance(self.band, (int, float))
                                          and math.isfinite(self.band) and self.band > 0):
            raise InputError(f"ftr: band={self.band!r}; give a half-width > 0 in rad/s, or "
                             "leave it out (0.29 of the fundamental)")
        if self.noise not in ("white", "coloured", "auto"):
            raise InputError("ftr: noise must be 'white', 'coloured' or 'auto'")

    # -- the regression -------------------------------------------------------------
    def transforms(self, record: PreparedRecord, terms: tuple[Term, ...],
                   harmonics: tuple[int, ...] | None = None,
                   joint_trim: bool = True) -> dict[str, Any]:
        """Frequencies, -w^2 X and the regressor transforms (complex), plus what was done.

        ``harmonics``: the bands to use (default the setting). omega0 and the
        trim are the prepared record's.
        """
        from ..derivatives import smoothed_state

        harmonics = self.harmonics if harmonics is None else harmonics
        if not record.is_uniform:
            raise RecordError("ftr needs uniform sampling (finite Fourier transforms); "
                              "resample the record first")
        if any(t.is_constant for t in terms):
            raise IdentifiabilityError("ftr: the constant term 1 has no transform at the "
                                       "record's Fourier frequencies; leave it out (the trim "
                                       "is removed first) or use ee/oe")
        if any(t.is_input for t in terms) and record.u is None:
            raise InputError("terms include u but the record has no input column")
        n = record.n
        if n < 64:
            raise RecordError(f"ftr needs a longer record ({n} samples)")
        dt = record.dt
        T = (n - 1) * dt
        omega0 = record.omega0
        if not record.oscillates:
            raise RecordError("the record does not oscillate: no dominant frequency; ftr "
                              "needs an oscillation to place its bands")
        dw = 2 * math.pi / T
        nyq = math.pi / dt
        k = _band_bins(omega0, harmonics, self.half_band(omega0), dw, 0.8 * nyq)
        if k.size < len(terms) + 2:
            raise RecordError(f"ftr: only {k.size} Fourier frequencies fall in the bands; "
                              "give a longer record")
        w = k * dw
        weights = end_corrected_weights(n) * dt

        def ft(sig: np.ndarray) -> np.ndarray:
            y = weights * sig
            folded = y[:-1].copy()
            folded[0] += y[-1]  # e^{-j w_k T} = 1: the last sample sits on the first
            return np.fft.fft(folded)[k]

        chi = record.chi
        # the transform of chi - trim, linear in the trim (the end-corrected weights give a
        # constant a small transform near the ends, so it is kept rather than dropped)
        X_chi, X_one = ft(chi), ft(np.ones(n))
        nonlinear = [tm for tm in terms if tm not in (_CHI, _CHIDOT) and not
                     (tm.is_input and tm.degree == 0)]
        dinfo: dict[str, Any] = {}
        xs = xd = chi
        if nonlinear:
            # nonlinear terms on a smoothed state (the filter keeps constants: the state
            # for a trim is xs - trim)
            xs, xd, dinfo = smoothed_state(chi, omega0, dt)

        def columns(trim: float) -> np.ndarray:
            X = X_chi - trim * X_one
            cols = []
            for tm in terms:
                if tm == _CHI:
                    cols.append(X)
                elif tm == _CHIDOT:
                    cols.append(1j * w * X)
                elif tm.is_input and tm.degree == 0:
                    cols.append(ft(record.u))
                else:
                    cols.append(ft(tm.evaluate(xs - trim, xd, record.u)))
            return np.column_stack(cols)

        trim_column = None
        if joint_trim and needs_joint_trim(terms, self.trim):
            # even terms: the trim is a parameter of the regression (variable projection),
            # with the end terms c0 + c1 j w as in the fit
            ends = np.column_stack((np.ones_like(w), 1j * w))

            def rss(trim: float) -> float:
                M = np.column_stack((columns(trim), ends))
                y = -(w**2) * (X_chi - trim * X_one)
                Mr, yr = np.vstack((M.real, M.imag)), np.concatenate((y.real, y.imag))
                th, *_ = np.linalg.lstsq(Mr, yr, rcond=None)
                r = yr - Mr @ th
                return float(r @ r)

            trim = profile_trim(record, rss)
            # d(A theta)/d trim needs theta: the column's terms' derivative, one per term
            h = 1e-6 * max(float(np.ptp(chi)), 1e-12)
            trim_column = (columns(trim - h) - columns(trim + h)) / (2 * h)
        else:
            trim, _ = record.trim(self.trim)
        X = X_chi - trim * X_one
        return {"w": w, "y": -(w**2) * X, "A": columns(trim), "X": X, "trim": trim,
                "omega0": omega0,
                "dinfo": dinfo, "T": T, "trim_columns": trim_column, "X_one": X_one}

    def build_regression(self, prepared: PreparedRecord, terms: tuple[Term, ...]) -> Regression:
        """The weighted real regression, for model-structure selection.

        Columns: the terms, then the two end terms c0, c1 (nuisance, always
        kept). Weights 1/|-w^2 - D_chi - j w D_chidot| (on the complex
        equations; squared on the real rows) from a fit of the linear terms
        alone, so no candidate set shapes its own weights. Bands around every
        harmonic up to the highest odd one asked for (even harmonics too,
        where the even terms live). The weighted frequency residuals are near
        white.
        """
        # selection searches this regression over a candidate set with even terms: the
        # envelope mid-line trim and the bands 1..top keep it the regression the
        # selection rules were calibrated on (a trim profiled over ten candidate terms,
        # and the DC band, made chi^3 and chi*chidot^2 trade places at noise 0.01)
        harmonics = tuple(h for h in self._bands(terms) if h > 0)
        tr = self.transforms(prepared, terms, harmonics, joint_trim=False)
        tr_lin = self.transforms(prepared, (_CHI, _CHIDOT), harmonics, joint_trim=False)
        w, y = tr["w"], tr["y"]
        base = np.column_stack((tr_lin["A"], np.ones_like(w), 1j * w))
        th = _lstsq(np.vstack((base.real, base.imag)), np.concatenate((y.real, y.imag)))
        H = _linear_part(w, th, 0, 1)
        sw = 1.0 / np.maximum(np.abs(H), H_FLOOR * tr["omega0"] ** 2)
        full = np.column_stack((tr["A"], np.ones_like(w), 1j * w)) * sw[:, None]
        yw = y * sw
        X = np.vstack((full.real, full.imag))
        yr = np.concatenate((yw.real, yw.imag))
        return Regression(X, yr, tuple(t.name for t in terms),
                          nuisance=("end term c0", "end term c1"), residuals="white",
                          weights=np.concatenate((sw, sw)), trim=tr["trim"],
                          info={"omega0": tr["omega0"], "harmonics": list(harmonics)})

    def half_band(self, omega0: float) -> float:
        """Half-width of each band, rad/s: the setting, or BAND_SHARE * omega0."""
        return float(self.band) if self.band is not None else BAND_SHARE * omega0

    def _bands(self, terms: tuple[Term, ...]) -> tuple[int, ...]:
        """The harmonics whose bands enter the fit: the setting's, and every harmonic up to
        its highest where a term is even (even terms live at 0, 2 omega, 4 omega, ...)."""
        if any(not t.is_odd and not t.is_input for t in terms):
            return tuple(range(0, max(self.harmonics) + 1))
        return tuple(self.harmonics)

    def _fit(self, record: PreparedRecord, terms: tuple[Term, ...]) -> Identification:
        bands = self._bands(terms)
        tr = self.transforms(record, terms, bands)
        w, y, A = tr["w"], tr["y"], tr["A"]
        p = len(terms)
        # c0 + c1 j w absorb the record's ends
        full = np.column_stack((A, np.ones_like(w), 1j * w))
        Ar = np.vstack((full.real, full.imag))
        yr = np.concatenate((y.real, y.imag))
        i_chi = terms.index(_CHI) if _CHI in terms else None
        i_dot = terms.index(_CHIDOT) if _CHIDOT in terms else None
        band_of = _band_index(w, tr["omega0"], bands)
        wt = np.ones(w.size)
        theta = _lstsq(Ar, yr)
        noise_mode = "white"
        band_noise = None
        for _ in range(self.iterations if self.weighting else 0):
            wt, band_noise, coloured, _ = self._weights(tr, full, theta, band_of, i_chi, i_dot)
            if coloured:
                noise_mode = "coloured"
            sw = np.sqrt(np.concatenate((wt, wt)))
            theta = _lstsq(Ar * sw[:, None], yr * sw)
        sw = np.sqrt(np.concatenate((wt, wt)))
        rw = (yr - Ar @ theta) * sw
        trim_fitted = tr["trim_columns"] is not None
        if trim_fitted:
            # the trim was fitted with the coefficients: its Jacobian column joins theirs,
            # so its uncertainty enters their covariance (variable projection)
            g = -(tr["trim_columns"] @ theta[:p]) - (w**2) * tr["X_one"]
            Ar = np.column_stack((Ar, np.concatenate((g.real, g.imag))))
        cov_full, cov, se = _covariance(Ar * sw[:, None], rw, p)
        diag: dict[str, Any] = {"n_frequencies": int(w.size), "omega0": tr["omega0"],
                                "bands": list(bands), "weighting": self.weighting,
                                "weights": "band noise spectrum" if noise_mode == "coloured"
                                else "white", "end_terms": theta[p:].tolist(),
                                "n_samples": record.n}
        if trim_fitted:
            diag.update(trim_fitted=True, trim_se=float(np.sqrt(max(cov_full[-1, -1], 0.0))))
        if band_noise is not None:
            diag["band_noise"] = {int(h): float(v) for h, v in zip(bands, band_noise)}
        if tr["dinfo"]:
            diag["differentiation"] = tr["dinfo"]
        warnings, trusted = _identifiability(terms, theta[:p], cov, diag)

        fitted = full @ theta  # the end terms are part of the fit, so of its fitted values
        return Identification(self.name, terms, theta[:p], std_errors=se, cov=cov,
                              trim=tr["trim"], diagnostics=diag, warnings=warnings,
                              trusted=trusted, nobs=int(w.size), resid=y - fitted,
                              fittedvalues=fitted, resid_index=w,
                              resid_kind="frequency domain: -w^2 X(w) minus the model's "
                              "transform, unweighted",
                              bse_kind="weighted least squares in the frequency domain"
                              + (" (coloured-noise weights)" if noise_mode == "coloured" else ""))


    def _weights(self, tr: dict[str, Any], full: np.ndarray, theta: np.ndarray,
                 band_of: np.ndarray, i_chi: int | None,
                 i_dot: int | None) -> tuple[np.ndarray, np.ndarray | None, bool, np.ndarray]:
        """One record's frequency weights 1 / (|H(w)|^2 S(w)) at the estimate ``theta``
        (the shared coefficients, then that record's end terms c0, c1).

        Returns (weights, band noise levels or None where ``noise="white"``, whether the
        noise was taken as coloured, the unweighted complex residuals).
        """
        H = _linear_part(tr["w"], theta, i_chi, i_dot)
        wt = 1.0 / np.maximum(np.abs(H) ** 2, (H_FLOOR * tr["omega0"] ** 2) ** 2)
        resid = tr["y"] - full @ theta
        level = None
        coloured = False
        if self.noise != "white":
            level = _band_noise(resid * np.sqrt(wt), band_of)
            if self.noise == "coloured" or _is_coloured(level, band_of):
                coloured = True
                wt = wt / level[band_of]
        return wt, level, coloured, resid

    def _fit_records(self, prepared: list[PreparedRecord], terms: tuple[Term, ...],
                     labels: list[str]) -> tuple[Identification, list[JointPart]]:
        """One weighted frequency-domain regression of every record's equations.

        Each record has its own transforms at its own frequencies, its own end
        terms c0 + c1 j w (it starts and ends at its own states) and its own trim;
        the coefficients are shared. The weights are the single-record fit's,
        1 / (|H(w)|^2 S(w)) at the current estimate, per record, each record's also
        divided by its own weighted residual variance, so that a noisier record
        counts for less. Standard errors from the stacked weighted regression.
        """
        bands = self._bands(terms)
        trs = [self.transforms(rec, terms, bands) for rec in prepared]
        p, k = len(terms), len(trs)
        ncol = p + 2 * k
        fulls = [np.column_stack((tr["A"], np.ones_like(tr["w"]), 1j * tr["w"])) for tr in trs]

        def real_rows(j: int, M: np.ndarray) -> np.ndarray:
            # record j's rows (real, then imaginary parts): shared columns, then its own
            # end terms in its own slot, zero in every other record's rows
            R = np.zeros((2 * M.shape[0], ncol))
            R[:, :p] = np.vstack((M.real[:, :p], M.imag[:, :p]))
            R[:, p + 2 * j:p + 2 * j + 2] = np.vstack((M.real[:, p:], M.imag[:, p:]))
            return R

        Ar = np.vstack([real_rows(j, M) for j, M in enumerate(fulls)])
        yr = np.concatenate([np.concatenate((tr["y"].real, tr["y"].imag)) for tr in trs])
        i_chi = terms.index(_CHI) if _CHI in terms else None
        i_dot = terms.index(_CHIDOT) if _CHIDOT in terms else None
        band_of = [_band_index(tr["w"], tr["omega0"], bands) for tr in trs]

        def own(theta: np.ndarray, j: int) -> np.ndarray:
            return np.concatenate((theta[:p], theta[p + 2 * j:p + 2 * j + 2]))

        wts = [np.ones(tr["w"].size) for tr in trs]
        theta = _lstsq(Ar, yr)
        modes = ["white"] * k
        for _ in range(self.iterations if self.weighting else 0):
            for j, tr in enumerate(trs):
                wt, _, coloured, resid = self._weights(tr, fulls[j], own(theta, j), band_of[j],
                                                       i_chi, i_dot)
                if coloured:
                    modes[j] = "coloured"
                # the record's own noise level: the weighted residual variance
                wts[j] = wt / max(float(np.mean(np.abs(resid) ** 2 * wt)), 1e-300)
            sw = np.sqrt(np.concatenate([np.concatenate((wt, wt)) for wt in wts]))
            theta = _lstsq(Ar * sw[:, None], yr * sw)
        sw = np.sqrt(np.concatenate([np.concatenate((wt, wt)) for wt in wts]))
        rw = (yr - Ar @ theta) * sw
        extra = []
        for j, tr in enumerate(trs):
            if tr["trim_columns"] is not None:
                # the record's fitted trim: its own Jacobian column (variable projection)
                g = -(tr["trim_columns"] @ theta[:p]) - (tr["w"] ** 2) * tr["X_one"]
                col = np.zeros(yr.size)
                col[_real_slices(trs)[j]] = np.concatenate((g.real, g.imag))
                extra.append(col)
        A_all = np.column_stack([Ar, *extra]) if extra else Ar
        _, cov, se = _covariance(A_all * sw[:, None], rw, p)
        diag: dict[str, Any] = {"n_frequencies": int(sum(tr["w"].size for tr in trs)),
                                "omega0": [tr["omega0"] for tr in trs], "bands": list(bands),
                                "weighting": self.weighting, "weights": modes,
                                "end_terms": [theta[p + 2 * j:p + 2 * j + 2].tolist()
                                              for j in range(k)],
                                "trims": [tr["trim"] for tr in trs],
                                "n_samples": int(sum(rec.n for rec in prepared))}
        warnings, trusted = _identifiability(terms, theta[:p], cov, diag)
        fitted = np.concatenate([M @ own(theta, j) for j, M in enumerate(fulls)])
        y = np.concatenate([tr["y"] for tr in trs])
        res = Identification(self.name, terms, theta[:p], std_errors=se, cov=cov,
                             trim=trs[0]["trim"], diagnostics=diag, warnings=warnings,
                             trusted=trusted, nobs=int(y.size), resid=y - fitted,
                             fittedvalues=fitted,
                             resid_index=np.concatenate([tr["w"] for tr in trs]),
                             resid_kind="frequency domain: -w^2 X(w) minus the model's "
                             "transform, unweighted, the records in turn",
                             bse_kind=f"weighted least squares in the frequency domain over "
                             f"{k} records, each weighted by its own residual level")
        return res, [JointPart(trim=tr["trim"]) for tr in trs]


def _covariance(Aw: np.ndarray, rw: np.ndarray,
                p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(full covariance, the coefficients' p x p block, their standard errors) of the
    weighted real regression ``Aw`` with weighted residuals ``rw``: s^2 (Aw'Aw)^-1."""
    dof = max(Aw.shape[0] - Aw.shape[1], 1)
    s2 = float(rw @ rw) / dof
    cov_full = s2 * _inv_normal(Aw)
    cov = cov_full[:p, :p]
    return cov_full, cov, np.sqrt(np.clip(np.diag(cov), 0, None))


def _real_slices(trs: list[dict[str, Any]]) -> list[slice]:
    """Each record's rows (real and imaginary parts) in a stacked ftr regression."""
    out, at = [], 0
    for tr in trs:
        out.append(slice(at, at + 2 * tr["w"].size))
        at += 2 * tr["w"].size
    return out


def _column_scale(A: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(A, axis=0)
    return np.where(norms > 0, norms, 1.0)


def _lstsq(A: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares on unit-norm columns, scaled back.

    The columns span many decades on a record far from radians and seconds: the
    end term c0's column is ones whatever the record, a 1e-12-rad oscillation's
    chidot*|chi| column is ~1e-24, and lstsq's rank cut (relative to the largest
    singular value) silently drops it -- a trusted answer 1e17 off. Equilibrated,
    the cut sees the columns' directions, not their units.
    """
    scale = _column_scale(A)
    theta, *_ = np.linalg.lstsq(A / scale, y, rcond=None)
    return theta / scale


def _inv_normal(A: np.ndarray) -> np.ndarray:
    """(A'A)^-1 through the equilibrated columns (as :func:`_lstsq`); a singular
    system is a RecordError, not a LinAlgError."""
    scale = _column_scale(A)
    As = A / scale
    try:
        inv = np.linalg.inv(As.T @ As)
    except np.linalg.LinAlgError:
        raise RecordError(f"ftr: the frequency-domain regression is singular on this record "
                          f"({A.shape[0] // 2} frequencies in the bands for {A.shape[1]} "
                          "unknowns, or two terms alike); give a longer record or use fewer "
                          "terms") from None
    return inv / np.outer(scale, scale)


def _band_bins(omega0: float, harmonics: tuple[int, ...], band: float, dw: float,
               w_max: float) -> np.ndarray:
    """The sorted Fourier bin numbers k (w_k = k dw, 1 <= k, w_k < ``w_max``) within
    +-``band`` of each harmonic ``h omega0``.

    The upper limit is applied to the bounds, not bin by bin: a band is in
    rad/s, so on a record whose time unit is large (nanoseconds read as
    seconds: dw ~ 1e-10) a band spans billions of bins, almost all beyond
    ``w_max``; bounded there, the work is at most the record's own bins.
    """
    # the last bin below w_max: at most ~n/2 for w_max under the Nyquist limit
    top = math.ceil(w_max / dw) if math.isfinite(w_max / dw) else 0
    parts = []
    for h in harmonics:  # a handful of harmonics, not a loop over frequencies
        lo = (h * omega0 - band) / dw
        hi = (h * omega0 + band) / dw
        if not (math.isfinite(lo) and math.isfinite(hi)):
            continue
        lo_k = max(1, math.ceil(lo))
        hi_k = min(top, math.floor(hi))
        if hi_k >= lo_k:
            parts.append(np.arange(lo_k, hi_k + 1))
    if not parts:
        return np.empty(0, dtype=int)
    k = np.unique(np.concatenate(parts))
    return k[k * dw < w_max]  # the exact limit, as w = k dw is computed below


def _linear_part(w: np.ndarray, theta: np.ndarray, i_chi: int | None,
                 i_dot: int | None) -> np.ndarray:
    d1 = theta[i_chi] if i_chi is not None else 0.0
    d2 = theta[i_dot] if i_dot is not None else 0.0
    return -(w**2) - d1 - 1j * w * d2


def _band_index(w: np.ndarray, omega0: float, harmonics: tuple[int, ...]) -> np.ndarray:
    centres = np.array([h * omega0 for h in harmonics])
    return np.argmin(np.abs(w[:, None] - centres[None, :]), axis=1)


def _band_noise(e: np.ndarray, band_of: np.ndarray) -> np.ndarray:
    """Mean |weighted residual|^2 per band (the noise spectrum seen through 1/H)."""
    out = np.ones(int(band_of.max()) + 1)
    for b in range(out.size):
        sel = band_of == b
        if sel.any():
            out[b] = float(np.mean(np.abs(e[sel]) ** 2))
    return out / np.max(out)


def _is_coloured(level: np.ndarray, band_of: np.ndarray) -> bool:
    """A band-to-band spread of the noise level beyond what chance gives for white noise."""
    counts = np.bincount(band_of, minlength=level.size)
    used = counts > 0
    if used.sum() < 2:
        return False
    # a mean of 2m chi-square(1) terms has relative sd 1/sqrt(m): allow 4 sd
    m = counts[used].min()
    return bool(level[used].max() / level[used].min() > 1 + 4 / math.sqrt(m))


def _identifiability(terms: tuple[Term, ...], coef: np.ndarray, cov: np.ndarray,
                     diag: dict[str, Any]) -> tuple[list[str], bool]:
    """The identifiability rule (:mod:`rockid.identifiability`) at ftr's limit, with the
    combination the record determines when two terms cannot be separated."""
    warnings: list[str] = []
    trusted = True
    if len(terms) < 2:
        return warnings, trusted
    verdict = assess([t.name for t in terms], cov=cov, coef=coef,
                     correlation_limit=SEPARABLE_LIMIT)
    diag["max_correlation"] = verdict.max_correlation()
    if verdict.confounded:
        a, b = verdict.pair_names
        combo = verdict.combination
        diag["identifiable_combination"] = combo
        trusted = False
        warnings.append(f"ftr: {a} and {b} are not separable on this "
                        f"record (correlation {verdict.correlation:+.4f}); only "
                        f"{combo['expression']} = {combo['value']:.5g} ± "
                        f"{combo['std_error']:.2g} is identified (a record without "
                        "a growth or decay transient holds one amplitude)")
    return warnings, trusted
