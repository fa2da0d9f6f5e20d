"""The result every estimator returns: an immutable :class:`Identification`.

It reads like a statsmodels results object, indexed by term name:
``params``, ``bse``, ``cov_params()``, ``tvalues``, ``conf_int(alpha)``,
``nobs``, ``resid``, ``fittedvalues``, ``predict(record)`` and ``summary()``.

Immutable because one result is handed to the CLI, the bench and the user at
once: nothing may change it behind their backs. Assigning an attribute raises
``AttributeError``; ``diagnostics`` is a read-only mapping and ``warnings`` a
tuple. A changed copy comes from :meth:`Identification.replace`.

The saved form is the ``identify --json`` document (contract 3):
``res.save(path)`` writes it and :func:`load_result` reads it back with the
same method, terms, params, bse, cov_params, trim, trusted and warnings. The
residuals, fitted values and any posterior or bootstrap draws are arrays as
long as the record; they are left out of the document (which keeps only
their summary statistics) and go to a side file ``<stem>.npz`` when asked
(``save(path, arrays=True)``; always when the result carries draws).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InputError
from .model import LimitCycle, RollModel
from .terms import Term, parse_terms

if TYPE_CHECKING:  # pandas stays a lazy import (it costs ~0.3 s)
    import pandas as pd

    from .records import RollRecord

__all__ = ["Identification", "RecordFit", "load_result"]

#: the keys an Identification takes, in order; replace() and pickling use them
_INIT = ("method", "terms", "coefficients", "std_errors", "cov", "trim", "runtime_s",
         "diagnostics", "warnings", "trusted", "bse_kind", "nobs", "resid", "fittedvalues",
         "resid_index", "resid_kind", "noise_std", "fit_statistics", "draws", "draws_kind",
         "adequacy", "records")


@dataclass(frozen=True)
class RecordFit:
    """How one record of a fit to several records (``rockid.identify([rec1, rec2, ...])``)
    is fitted by the shared coefficients.

    ``label`` names the record (its file name, or ``record k``); ``trim`` is its
    own trim (rad) and ``x0``/``v0`` its own initial state where the method fits
    one (oe; None otherwise). ``residual_rms`` is the rms of the record minus the
    shared model's segment simulation (rad on chi, :func:`rockid.adequacy.assess`:
    the one judge every method shares), ``noise_std`` the record's own white-noise
    estimate (rad; at least ``JUDGE_FLOOR`` of its range, the judge's accuracy)
    and ``ratio`` their quotient: near 1 for a record the model describes.
    ``loo_ratio`` is the same for the closest other record's own model (its
    single-record fit): a record of another model stands out there, where the
    joint model, dragged by it, misses every record. ``fit_rms`` is the rms of the
    method's own residuals on the record where those are on chi (oe), else None.
    ``verdict`` is the record's adequacy verdict under the joint model; ``worst``
    marks the record with the largest ``loo_ratio``.
    """

    label: str
    nobs: int
    trim: float
    residual_rms: float | None
    noise_std: float
    ratio: float | None
    loo_ratio: float | None
    verdict: str
    x0: float | None = None
    v0: float | None = None
    fit_rms: float | None = None
    worst: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The record's entry of the ``records`` list of ``identify --json``."""
        return _jsonable(asdict(self))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RecordFit:
        """The entry :meth:`to_dict` wrote (JSON's null for a non-finite number)."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def _frozen(a: Any, dtype: Any = float) -> np.ndarray | None:
    """A read-only copy, so that no view handed out can change the result."""
    if a is None:
        return None
    out = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


class Identification:
    """An identified model and how it was obtained (immutable).

    ``std_errors`` is None where the method has none (then ``bse``,
    ``tvalues`` and ``cov_params()`` are None). ``warnings`` lists failed
    assumptions; ``trusted`` is False when any is serious enough that the
    answer should not be used as it is.

    ``resid`` and ``fittedvalues`` live where the method fits, so they are
    comparable only within one method (``resid + fittedvalues`` is the
    method's observed target, ``resid_kind`` says which):

    - ``bt``: on F(t) = C1 q + C2 q' + f, the B–T target moment on the fit
      window (rad/s^2), indexed by time;
    - ``ftr``: in the frequency domain, complex, -w^2 X(w) minus the model's
      transform (end terms included), unweighted, indexed by omega (rad/s);
    - ``oe``: on chi itself (rad), the record minus the simulated output,
      indexed by time (``fittedvalues`` includes the trim, so
      ``resid + fittedvalues`` is the record's chi);
    - ``ee`` and ``sindy``: on the estimated chi'' (rad/s^2), indexed by time.

    ``nobs`` is the number of observations of that fit (samples; frequencies
    for ``ftr``). ``draws`` holds posterior or bootstrap draws of the
    coefficients (one row per draw, one column per term) when the method made
    them; ``draws_kind`` says which. ``adequacy`` is the model-adequacy block
    (:func:`rockid.adequacy.assess`: residual rms, noise, Ljung–Box p, the
    simulation's NRMSE and the verdict), set by ``Estimator.fit``.
    """

    __slots__ = ("method", "terms", "coefficients", "std_errors", "cov", "trim", "runtime_s",
                 "diagnostics", "warnings", "trusted", "bse_kind", "resid_kind", "noise_std",
                 "draws", "draws_kind", "adequacy", "records", "_nobs", "_resid", "_fitted",
                 "_resid_index", "_fit_statistics", "_lco")

    def __init__(self, method: str, terms: Iterable[Term | str], coefficients: Any, *,
                 std_errors: Any = None, cov: Any = None, trim: float = 0.0,
                 runtime_s: float = 0.0, diagnostics: Mapping[str, Any] | None = None,
                 warnings: Iterable[str] | None = None, trusted: bool = True,
                 bse_kind: str | None = None, nobs: int | None = None, resid: Any = None,
                 fittedvalues: Any = None, resid_index: Any = None,
                 resid_kind: str | None = None, noise_std: float | None = None,
                 fit_statistics: Mapping[str, Any] | None = None, draws: Any = None,
                 draws_kind: str | None = None,
                 adequacy: Mapping[str, Any] | None = None,
                 records: Iterable[RecordFit] | None = None) -> None:
        terms = parse_terms(terms if isinstance(terms, str) else tuple(terms))
        coef = _frozen(coefficients).reshape(-1)
        if coef.size != len(terms):
            raise InputError(f"{len(terms)} terms but {coef.size} coefficients")
        se = None if std_errors is None else _frozen(std_errors).reshape(-1)
        cov = None if cov is None else _frozen(cov).reshape(len(terms), len(terms))
        draws = None if draws is None else _frozen(draws).reshape(-1, len(terms))
        if cov is None and draws is not None and draws.shape[0] > 1:
            cov = _frozen(np.cov(draws, rowvar=False).reshape(len(terms), len(terms)))
        if (resid is None) != (fittedvalues is None):
            raise InputError("resid and fittedvalues come together (their sum is the target)")
        cplx = resid is not None and (np.iscomplexobj(resid) or np.iscomplexobj(fittedvalues))
        kind = complex if cplx else float
        resid = _frozen(resid, kind)
        fitted = _frozen(fittedvalues, kind)
        if resid is not None and resid.shape != fitted.shape:
            raise InputError("resid and fittedvalues differ in length")
        if nobs is None:
            nobs = resid.size if resid is not None else (diagnostics or {}).get("n_samples")
        put = object.__setattr__
        put(self, "method", str(method))
        put(self, "terms", terms)
        put(self, "coefficients", coef)
        put(self, "std_errors", se)
        put(self, "cov", cov)
        put(self, "trim", float(trim))
        put(self, "runtime_s", float(runtime_s))
        put(self, "diagnostics", MappingProxyType(dict(diagnostics or {})))
        put(self, "warnings", tuple(str(w) for w in (warnings or ())))
        put(self, "trusted", bool(trusted))
        put(self, "bse_kind", bse_kind)
        put(self, "resid_kind", resid_kind)
        put(self, "noise_std", None if noise_std is None else float(noise_std))
        put(self, "draws", draws)
        put(self, "draws_kind", draws_kind)
        put(self, "adequacy", None if adequacy is None else MappingProxyType(dict(adequacy)))
        put(self, "records", None if records is None else tuple(records))
        put(self, "_nobs", None if nobs is None else int(nobs))
        put(self, "_resid", resid)
        put(self, "_fitted", fitted)
        put(self, "_resid_index", _frozen(resid_index))
        put(self, "_fit_statistics", None if fit_statistics is None else dict(fit_statistics))
        put(self, "_lco", False)  # not computed yet (None is "no limit cycle")

    # -- immutability ------------------------------------------------------------------
    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"Identification is immutable: use .replace({name}=...) for a "
                             "changed copy")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("Identification is immutable")

    def _init_kwargs(self) -> dict[str, Any]:
        return {"method": self.method, "terms": self.terms, "coefficients": self.coefficients,
                "std_errors": self.std_errors, "cov": self.cov, "trim": self.trim,
                "runtime_s": self.runtime_s, "diagnostics": dict(self.diagnostics),
                "warnings": self.warnings, "trusted": self.trusted, "bse_kind": self.bse_kind,
                "nobs": self._nobs, "resid": self._resid, "fittedvalues": self._fitted,
                "resid_index": self._resid_index, "resid_kind": self.resid_kind,
                "noise_std": self.noise_std, "fit_statistics": self._fit_statistics,
                "draws": self.draws, "draws_kind": self.draws_kind,
                "adequacy": None if self.adequacy is None else dict(self.adequacy),
                "records": self.records}

    def replace(self, **changes: Any) -> Identification:
        """A copy with some fields changed (the way estimators and ``fit`` add to a result).

        Fields not given are kept as they are, residuals included: a copy with
        other coefficients is no longer the fit its residuals came from.
        """
        unknown = set(changes) - set(_INIT)
        if unknown:
            raise InputError(f"Identification has no field {', '.join(sorted(unknown))}; "
                             f"its fields are {', '.join(_INIT)}")
        kw = self._init_kwargs()
        kw.update(changes)
        method, terms, coef = kw.pop("method"), kw.pop("terms"), kw.pop("coefficients")
        return Identification(method, terms, coef, **kw)

    def __reduce__(self) -> tuple[Any, ...]:
        # the read-only mapping does not pickle; rebuild from the constructor's arguments
        return (_rebuild, (self._init_kwargs(),))

    # -- statsmodels-like views ----------------------------------------------------
    @property
    def names(self) -> list[str]:
        return [t.name for t in self.terms]

    @property
    def params(self) -> pd.Series:
        import pandas as pd

        return pd.Series(self.coefficients, index=self.names, name="coefficient")

    @property
    def bse(self) -> pd.Series | None:
        if self.std_errors is None:
            return None
        import pandas as pd

        return pd.Series(self.std_errors, index=self.names, name="std_error")

    @property
    def tvalues(self) -> pd.Series | None:
        """params / bse (None where the method has no standard errors)."""
        if self.std_errors is None:
            return None
        import pandas as pd

        with np.errstate(divide="ignore", invalid="ignore"):
            t = self.coefficients / self.std_errors
        return pd.Series(t, index=self.names, name="t")

    def cov_params(self) -> pd.DataFrame | None:
        """Covariance of the estimates, labelled by term name (None where there is none).

        Where a method gives standard errors but no covariance, the diagonal
        bse^2 is all that is known, and that is what is returned.
        """
        if self.cov is None and self.std_errors is None:
            return None
        import pandas as pd

        cov = self.cov if self.cov is not None else np.diag(self.std_errors**2)
        return pd.DataFrame(np.array(cov), index=self.names, columns=self.names)

    def corr_params(self) -> pd.DataFrame | None:
        """Correlation of the estimates (from ``cov_params``)."""
        cov = self.cov_params()
        if cov is None:
            return None
        sd = np.sqrt(np.clip(np.diag(cov.to_numpy()), 0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            corr = cov.to_numpy() / np.outer(sd, sd)
        return cov.__class__(corr, index=cov.index, columns=cov.columns)

    def conf_int(self, alpha: float = 0.05) -> pd.DataFrame:
        """Normal-theory interval per term (DataFrame with columns lower, upper)."""
        import pandas as pd

        if self.std_errors is None:
            raise InputError(f"method '{self.method}' gives no standard errors, so no "
                             "confidence intervals")
        if not 0 < alpha < 1:
            raise InputError(f"conf_int: alpha must be between 0 and 1, got {alpha}")
        z = _norm_ppf(1 - alpha / 2)
        lo = self.coefficients - z * self.std_errors
        hi = self.coefficients + z * self.std_errors
        return pd.DataFrame({"lower": lo, "upper": hi}, index=self.names)

    @property
    def nobs(self) -> int | None:
        return self._nobs

    def _series(self, values: np.ndarray | None, name: str) -> pd.Series | None:
        if values is None:
            return None
        import pandas as pd

        index = None
        if self._resid_index is not None and self._resid_index.size == values.size:
            index = pd.Index(self._resid_index,
                             name="omega" if self.method == "ftr" else "t")
        return pd.Series(np.array(values), index=index, name=name)

    @property
    def resid(self) -> pd.Series | None:
        """Residuals of the fit, where the method fits (see the class docstring).

        None on a result loaded from JSON without its side file.
        """
        return self._series(self._resid, "resid")

    @property
    def fittedvalues(self) -> pd.Series | None:
        """The fitted target (resid + fittedvalues is what the method fitted)."""
        return self._series(self._fitted, "fitted")

    @property
    def fit_statistics(self) -> dict[str, Any]:
        """nobs, residual sigma and rms, R^2 and the record's estimated noise.

        From the residuals when the result has them, else as saved. The
        residual sigma is sqrt(sum |resid|^2 / (nobs - k)), k the number of
        terms; R^2 is 1 - SSR / SST about the target's mean.
        """
        if self._resid is None:
            out = dict(self._fit_statistics or {})
        else:
            out = _statistics(self._resid, self._fitted, len(self.terms))
        out.setdefault("nobs", self.nobs)
        out["noise_std"] = self.noise_std
        out["resid_kind"] = self.resid_kind
        return out

    @property
    def model(self) -> RollModel:
        return RollModel(self.terms, np.array(self.coefficients), self.trim)

    @property
    def lco(self) -> LimitCycle | None:
        """The identified model's stable limit cycle by harmonic balance (cheap)."""
        if self._lco is False:
            try:
                lco = self.model.limit_cycle(method="harmonic")
            except InputError:
                lco = None
            object.__setattr__(self, "_lco", lco)  # a cache, not a change of the result
        return self._lco  # type: ignore[return-value]

    def predict(self, record: RollRecord, *, x0: float | None = None,
                v0: float | None = None, start: str = "fit",
                trim: float | None = None) -> np.ndarray:
        """The identified model's free run on ``record``'s time grid (chi, rad, trim included).

        The initial state, unless ``x0`` and ``v0`` are given: ``start="fit"``
        (default) the record's fitted initial state, the (x0, v0) whose run best
        matches the whole record in least squares
        (:func:`rockid.dynamics.fit_initial_state`, the start the bench scores
        records from); ``"samples"``: x0 = chi[0] - trim and v0 from a quadratic
        through the first samples, which on a noisy growing record sets the
        phase of the whole run by one noisy state (a correct model can look half
        a period off). Given only one of x0, v0, the other is read from the
        samples. The input ``u`` is the record's when the model has one.

        ``trim`` (rad): the record's trim, default the result's. A result fitted to
        several records has one trim per record (``records[k].trim``) and no trim
        of its own to give another record, so there ``trim`` must be given.
        """
        from .records import RollRecord
        from .signal import initial_rate

        if not isinstance(record, RollRecord):
            raise InputError("predict() takes a RollRecord (rockid.load_record or "
                             "rockid.simulate)")
        if start not in ("fit", "samples"):
            raise InputError(f"predict(): start={start!r} is not 'fit' or 'samples'")
        if trim is None:
            if self.records and len(self.records) > 1:
                raise InputError(f"predict(): this result fits one model to "
                                 f"{len(self.records)} records, each with its own trim; pass "
                                 "trim= for the record you predict (res.records[k].trim for "
                                 "the k-th fitted record)")
            trim = self.trim
        trim = float(trim)
        model = RollModel(self.terms, np.array(self.coefficients), trim)
        if model.needs_input and record.u is None:
            raise InputError("the model has an input term u but the record has no input column")
        hold = self.diagnostics.get("input_hold", "linear") if model.needs_input else "linear"
        if x0 is None and v0 is None and start == "fit":
            from .dynamics import fit_initial_state

            x0, v0 = fit_initial_state(model, record.t, record.chi,
                                       record.u if model.needs_input else None,
                                       input_hold=hold)
        x = record.chi - trim
        x0 = float(x[0]) if x0 is None else float(x0)
        v0 = initial_rate(record.t, x) if v0 is None else float(v0)
        # the input between samples as the fit read it (oe's input_hold)
        sim = model.simulate(t=record.t, x0=x0, v0=v0,
                             u=record.u if model.needs_input else None, input_hold=hold)
        return sim.chi

    def plot(self, record: RollRecord | None = None, path: str | os.PathLike[str] | None = None,
             ax: Any = None) -> Any:
        """The fit against the data: record and free simulation, residuals, their
        autocorrelation with its 95 % band (:func:`rockid.report.figures.fit_figure`).

        ``record`` is the record the result was fitted to (a result keeps no copy
        of it). ``path``: write a PNG there and return the path; else return the
        matplotlib Figure. ``ax``: three Axes to draw into instead of a new figure.
        """
        from .report.figures import fit_figure

        if record is None:
            raise InputError("plot() needs the record the result was fitted to: "
                             "res.plot(rec), rec from rockid.load_record (a result keeps "
                             "no copy of its record)")
        if self.records and len(self.records) > 1:
            # its residuals are every record's in turn, on one time axis each
            raise InputError(f"plot() draws one record's fit; this result fits one model to "
                             f"{len(self.records)} records: identify each record alone to "
                             "draw its fit (res.records gives each one's residual against "
                             "its noise)")
        return fit_figure(self, record, path, ax)

    # -- output ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON object of contract 3 (``identify --json``), also the saved form.

        Residuals, fitted values and draws are not in it (only their summary
        statistics: ``fit_statistics``, ``draws``); see :meth:`save`.
        """
        lco = self.lco
        names = self.names
        return {
            "method": self.method,
            "terms": names,
            "coefficients": {n: float(c) for n, c in zip(names, self.coefficients)},
            "std_errors": None if self.std_errors is None else
            {n: _num(s) for n, s in zip(names, self.std_errors)},
            "cov_params": None if self.cov is None else _jsonable(self.cov),
            "bse_kind": self.bse_kind,
            "trim": self.trim,
            "lco": None if lco is None else {"amplitude": lco.amplitude, "omega": lco.omega},
            "runtime_s": self.runtime_s,
            "trusted": self.trusted,
            "warnings": list(self.warnings),
            "nobs": self.nobs,
            "fit_statistics": _jsonable(self.fit_statistics),
            "draws": None if self.draws is None else _draw_summary(self.draws, names,
                                                                   self.draws_kind),
            "diagnostics": _jsonable(self.diagnostics),
            "adequacy": None if self.adequacy is None else _jsonable(self.adequacy),
            # a fit of several records only: a single record's document is unchanged
            **({} if self.records is None else
               {"records": [r.to_dict() for r in self.records]}),
        }

    def to_json(self, **kw: Any) -> str:
        return json.dumps(self.to_dict(), **kw)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Identification:
        """A result from the document :meth:`to_dict` wrote (``identify --json``)."""
        try:
            names = list(data["terms"])
            coefs = data["coefficients"]
            method = data["method"]
        except (KeyError, TypeError):
            raise InputError("a saved result needs 'method', 'terms' and 'coefficients' "
                             "(the JSON that identify --json writes)") from None
        if isinstance(coefs, Mapping):
            coefs = [coefs[n] for n in names]
        se = data.get("std_errors")
        if isinstance(se, Mapping):
            se = [_float(se[n]) for n in names]
        cov = data.get("cov_params")
        if cov is not None:
            cov = [[_float(v) for v in row] for row in cov]
        fit = data.get("fit_statistics") or {}
        return cls(method, parse_terms(names), [float(c) for c in coefs], std_errors=se,
                   cov=cov, trim=float(data.get("trim", 0.0) or 0.0),
                   runtime_s=float(data.get("runtime_s", 0.0) or 0.0),
                   diagnostics=data.get("diagnostics") or {},
                   warnings=data.get("warnings") or (),
                   trusted=bool(data.get("trusted", True)), bse_kind=data.get("bse_kind"),
                   nobs=data.get("nobs"), resid_kind=fit.get("resid_kind"),
                   noise_std=fit.get("noise_std"), fit_statistics=fit,
                   adequacy=data.get("adequacy"),
                   records=None if data.get("records") is None else
                   [RecordFit.from_dict(r) for r in data["records"]])

    @classmethod
    def from_json(cls, text: str) -> Identification:
        return cls.from_dict(_document(text, "the saved result"))

    def save(self, path: str | os.PathLike[str], *, arrays: bool | None = None) -> Path:
        """Write the ``identify --json`` document to ``path``.

        ``arrays=True`` also writes the residuals, fitted values and draws to
        ``<stem>.npz`` beside it (named in the document under ``arrays``);
        the default writes that side file only when the result has draws,
        the one thing its summary statistics cannot stand in for. Returns
        the JSON path.
        """
        path = Path(path)
        doc = self.to_dict()
        if arrays is None:
            arrays = self.draws is not None
        if arrays:
            side = path.with_suffix(".npz")
            store = {k: v for k, v in (("resid", self._resid), ("fittedvalues", self._fitted),
                                       ("resid_index", self._resid_index),
                                       ("draws", self.draws)) if v is not None}
            np.savez_compressed(side, **store)
            doc["arrays"] = side.name
        path.write_text(json.dumps(doc, indent=1) + "\n")
        return path

    # -- text ----------------------------------------------------------------------------
    def summary(self, alpha: float = 0.05) -> str:
        """A statsmodels-style table: settings, fit statistics, coefficients with
        their ``conf_int(alpha)`` interval, correlation of the estimates, warnings."""
        width = 72
        lines = ["=" * width, f"rockid identification: method {self.method}".center(width),
                 "=" * width]
        for key in ("fit_window", "regressors", "solver", "lse"):
            if key in self.diagnostics:
                lines.append(f"{key:>18}: {_fmt(self.diagnostics[key])}")
        lines.append(f"{'trim':>18}: {self.trim:.6g} rad")
        lines.append(f"{'runtime':>18}: {1e3 * self.runtime_s:.2f} ms")
        stats = self.fit_statistics
        if stats.get("nobs") is not None:
            lines.append(f"{'N':>18}: {stats['nobs']}")
        if stats.get("residual_sigma") is not None:
            lines.append(f"{'residual sigma':>18}: {_fmt(stats['residual_sigma'])}")
        if stats.get("resid_kind"):
            lines.append(f"{'residuals on':>18}: {stats['resid_kind']}")
        # R^2 of whitened features (bt's exact map) is near 1 by construction: the
        # residual sigma against 1 is what tells there
        if stats.get("r2") is not None and not str(stats.get("resid_kind") or "").startswith(
                "whitened"):
            lines.append(f"{'R^2':>18}: {stats['r2']:.6f}")
        if stats.get("noise_std") is not None:
            lines.append(f"{'estimated noise':>18}: {stats['noise_std']:.4g} rad on chi")
        lines.append("-" * width)
        head = f"{'term':<16}{'coef':>14}"
        ci = None
        if self.std_errors is not None:
            ci = self.conf_int(alpha).to_numpy()
            lo, hi = f"[{alpha / 2:g}", f"{1 - alpha / 2:g}]"
            head += f"{'std err':>14}{lo:>14}{hi:>14}"
        lines.append(head)
        lines.append("-" * width)
        for i, name in enumerate(self.names):
            row = f"{name:<16}{self.coefficients[i]:>14.6g}"
            if ci is not None:
                row += f"{self.std_errors[i]:>14.4g}{ci[i, 0]:>14.6g}{ci[i, 1]:>14.6g}"
            lines.append(row)
        lines.append("-" * width)
        if self.std_errors is None:
            lines.append("standard errors: none from this method")
        elif self.bse_kind:
            lines.append(f"standard errors: {self.bse_kind}")
        corr = self.corr_params()
        if corr is not None and len(self.terms) > 1:
            lines.append("correlation of the estimates:")
            c = corr.to_numpy()
            for i, name in enumerate(self.names):
                lines.append(f"  {name:<16}" + "".join(f"{c[i, j]:>+9.4f}" for j in range(i + 1)))
        if self.draws is not None:
            lines.append(f"draws: {self.draws.shape[0]} ({self.draws_kind or 'unspecified'})")
        lco = self.lco
        if lco is not None:
            lines.append(f"limit cycle (harmonic balance): amplitude {lco.amplitude:.5g} rad, "
                         f"omega {lco.omega:.5g} rad/s")
        adq = self.adequacy
        if adq is not None:
            lines.append(_adequacy_line(adq))
        for r in self.records or ():
            ratio = "n/a" if r.ratio is None else f"{r.ratio:.3g}x"
            loo = "n/a" if r.loo_ratio is None else f"{r.loo_ratio:.3g}x"
            lines.append(f"{r.label}: {r.nobs} samples, trim {r.trim:.4g} rad, simulation "
                         f"residual {ratio} its noise {r.noise_std:.3g} rad ({r.verdict}), "
                         f"{loo} by the closest other's{' <- fits worst' if r.worst else ''}")
        for note in self.diagnostics.get("checks", {}).get("notes", []):
            lines.append(f"note: {note}")
        for w in self.warnings:
            lines.append(f"WARNING: {w}")
        lines.append("=" * width)
        return "\n".join(lines)

    def __repr__(self) -> str:
        body = ", ".join(f"{n}={c:.6g}" for n, c in zip(self.names, self.coefficients))
        return f"Identification(method={self.method!r}, {body})"


def _document(text: str, where: str) -> dict[str, Any]:
    """The JSON object of a saved result (``identify --json``), or a one-line error."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{where} is not valid JSON ({exc.msg}); give the output of "
                         "identify --json") from None
    if not isinstance(data, dict):
        raise InputError(f"{where} is not one JSON object (the output of identify --json)")
    return data


def load_result(path: str | os.PathLike[str]) -> Identification:
    """A result saved by ``res.save(path)`` or printed by ``rockid identify --json``.

    The side file of arrays (residuals, fitted values, draws) is read too
    when the document names one and it is there.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"no such file: {path}") from None
    data = _document(text, str(path))
    res = Identification.from_dict(data)
    side = data.get("arrays")
    if side and (path.parent / side).is_file():
        with np.load(path.parent / side) as z:
            arrs = {k: z[k] for k in z.files}
        res = res.replace(resid=arrs.get("resid"), fittedvalues=arrs.get("fittedvalues"),
                          resid_index=arrs.get("resid_index"), draws=arrs.get("draws"),
                          draws_kind=(data.get("draws") or {}).get("kind"))
    return res


def _adequacy_line(adq: Mapping[str, Any]) -> str:
    """One line of the adequacy block (:mod:`rockid.adequacy`) for ``summary()``."""
    def num(key: str, fmt: str) -> str:
        v = adq.get(key)
        return "n/a" if v is None else format(v, fmt)

    white = num("whiteness_p", ".3g") + (" (advisory)" if adq.get("whiteness_advisory") else "")
    return (f"adequacy: {adq.get('verdict')}; simulation NRMSE {num('nrmse_simulation', '.3g')}, "
            f"residual rms {num('residual_rms', '.3g')} rad vs noise "
            f"{num('noise_std', '.3g')} rad, Ljung-Box p {white}")


def _rebuild(kw: dict[str, Any]) -> Identification:
    kw = dict(kw)
    return Identification(kw.pop("method"), kw.pop("terms"), kw.pop("coefficients"), **kw)


def _statistics(resid: np.ndarray, fitted: np.ndarray, k: int) -> dict[str, Any]:
    n = int(resid.size)
    ssr = float(np.sum(np.abs(resid) ** 2))
    y = resid + fitted
    sst = float(np.sum(np.abs(y - np.mean(y)) ** 2))
    dof = max(n - k, 1)
    return {"nobs": n, "df_resid": dof, "residual_sigma": math.sqrt(ssr / dof),
            "residual_rms": math.sqrt(ssr / n) if n else None,
            "r2": 1 - ssr / sst if sst > 0 else None}


def _draw_summary(draws: np.ndarray, names: list[str], kind: str | None) -> dict[str, Any]:
    """What the JSON keeps of the draws: their count, mean, spread and 95 % range."""
    def per_term(v: np.ndarray) -> dict[str, float | None]:
        return {n: _num(x) for n, x in zip(names, v)}

    lo, hi = np.percentile(draws, [2.5, 97.5], axis=0)
    return {"kind": kind, "n": int(draws.shape[0]), "mean": per_term(draws.mean(axis=0)),
            "std": per_term(draws.std(axis=0, ddof=1) if draws.shape[0] > 1
                            else np.full(len(names), np.nan)),
            "q025": per_term(lo), "q975": per_term(hi)}


def _norm_ppf(p: float) -> float:
    """The standard normal quantile (stdlib: no scipy import for one number)."""
    from statistics import NormalDist  # ~10 ms to import: only when an interval is asked for

    return NormalDist().inv_cdf(p)


def _num(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _float(v: Any) -> float:
    # JSON has no NaN: a non-finite value was written as null
    return math.nan if v is None else float(v)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)) and all(isinstance(x, float) for x in v):
        return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
    return str(v)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return [_jsonable(obj.real), _jsonable(obj.imag)]
    return obj
