"""The estimator contract and the result every estimator returns.

Estimators follow scikit-learn: settings in ``__init__`` (stored unchanged),
work in ``fit(record)``, learned attributes end in ``_`` (``result_``,
``params_``), ``get_params``/``set_params`` work. The result, an
:class:`Identification`, reads like a statsmodels results object: ``params``,
``bse``, ``conf_int()``, ``summary()``, indexed by term name.
"""

from __future__ import annotations

import inspect
import json
import math
import time
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

from ..errors import InputError
from ..model import LimitCycle, RollModel
from ..records import RollRecord
from ..terms import Term, parse_terms

__all__ = ["Estimator", "Identification", "record_trim"]


class Identification:
    """An identified model and how it was obtained.

    ``std_errors`` is None where the method has none (then ``bse`` is None).
    ``warnings`` lists failed assumptions; ``trusted`` is False when any is
    serious enough that the answer should not be used as it is.
    """

    def __init__(self, method: str, terms: tuple[Term, ...], coefficients: np.ndarray, *,
                 std_errors: np.ndarray | None = None, cov: np.ndarray | None = None,
                 trim: float = 0.0, runtime_s: float = 0.0,
                 diagnostics: dict[str, Any] | None = None,
                 warnings: list[str] | None = None, trusted: bool = True,
                 bse_kind: str | None = None) -> None:
        self.method = method
        self.terms = tuple(terms)
        self.coefficients = np.asarray(coefficients, dtype=float)
        self.std_errors = None if std_errors is None else np.asarray(std_errors, dtype=float)
        self.cov = cov
        self.trim = float(trim)
        self.runtime_s = float(runtime_s)
        self.diagnostics = dict(diagnostics or {})
        self.warnings = list(warnings or [])
        self.trusted = bool(trusted)
        self.bse_kind = bse_kind
        self._lco: LimitCycle | None | bool = False

    # -- statsmodels-like views ----------------------------------------------------
    @property
    def names(self) -> list[str]:
        return [t.name for t in self.terms]

    @property
    def params(self):
        import pandas as pd

        return pd.Series(self.coefficients, index=self.names, name="coefficient")

    @property
    def bse(self):
        if self.std_errors is None:
            return None
        import pandas as pd

        return pd.Series(self.std_errors, index=self.names, name="std_error")

    def conf_int(self, alpha: float = 0.05):
        """Normal-theory interval per term (DataFrame with columns lower, upper)."""
        import pandas as pd

        if self.std_errors is None:
            raise InputError(f"method '{self.method}' gives no standard errors, so no "
                             "confidence intervals")
        z = _norm_ppf(1 - alpha / 2)
        lo = self.coefficients - z * self.std_errors
        hi = self.coefficients + z * self.std_errors
        return pd.DataFrame({"lower": lo, "upper": hi}, index=self.names)

    @property
    def model(self) -> RollModel:
        return RollModel(self.terms, self.coefficients, self.trim)

    @property
    def lco(self) -> LimitCycle | None:
        """The identified model's stable limit cycle by harmonic balance (cheap)."""
        if self._lco is False:
            try:
                self._lco = self.model.limit_cycle(method="harmonic")
            except InputError:
                self._lco = None
        return self._lco  # type: ignore[return-value]

    # -- output ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON object of contract 3 (``identify --json``)."""
        lco = self.lco
        return {
            "method": self.method,
            "terms": self.names,
            "coefficients": {n: float(c) for n, c in zip(self.names, self.coefficients)},
            "std_errors": None if self.std_errors is None else
            {n: float(s) for n, s in zip(self.names, self.std_errors)},
            "trim": self.trim,
            "lco": None if lco is None else {"amplitude": lco.amplitude, "omega": lco.omega},
            "runtime_s": self.runtime_s,
            "trusted": self.trusted,
            "warnings": self.warnings,
            "diagnostics": _jsonable(self.diagnostics),
        }

    def to_json(self, **kw: Any) -> str:
        return json.dumps(self.to_dict(), **kw)

    def summary(self) -> str:
        width = 72
        lines = ["=" * width, f"rockid identification: method {self.method}".center(width),
                 "=" * width]
        for key in ("n_samples", "fit_window", "regressors", "solver", "lse"):
            if key in self.diagnostics:
                lines.append(f"{key:>14}: {_fmt(self.diagnostics[key])}")
        lines.append(f"{'trim':>14}: {self.trim:.6g} rad")
        lines.append(f"{'runtime':>14}: {1e3 * self.runtime_s:.2f} ms")
        lines.append("-" * width)
        head = f"{'term':<16}{'coef':>14}"
        if self.std_errors is not None:
            head += f"{'std err':>14}{'[0.025':>14}{'0.975]':>14}"
        lines.append(head)
        lines.append("-" * width)
        for i, name in enumerate(self.names):
            row = f"{name:<16}{self.coefficients[i]:>14.6g}"
            if self.std_errors is not None:
                s = self.std_errors[i]
                row += f"{s:>14.4g}{self.coefficients[i] - 1.96 * s:>14.6g}"
                row += f"{self.coefficients[i] + 1.96 * s:>14.6g}"
            lines.append(row)
        lines.append("-" * width)
        if self.std_errors is None:
            lines.append("standard errors: none from this method")
        elif self.bse_kind:
            lines.append(f"standard errors: {self.bse_kind}")
        lco = self.lco
        if lco is not None:
            lines.append(f"limit cycle (harmonic balance): amplitude {lco.amplitude:.5g} rad, "
                         f"omega {lco.omega:.5g} rad/s")
        for note in self.diagnostics.get("checks", {}).get("notes", []):
            lines.append(f"note: {note}")
        for w in self.warnings:
            lines.append(f"WARNING: {w}")
        lines.append("=" * width)
        return "\n".join(lines)

    def __repr__(self) -> str:
        body = ", ".join(f"{n}={c:.6g}" for n, c in zip(self.names, self.coefficients))
        return f"Identification(method={self.method!r}, {body})"


class Estimator(ABC):
    """Base of every estimator. Subclasses implement ``_fit``."""

    name: ClassVar[str] = ""
    #: whether the method needs uniform sampling (uneven records are resampled)
    needs_uniform: ClassVar[bool] = True
    #: whether the estimator builds a linear-in-the-parameters regression that
    #: stepwise selection can work on (see ``regression``)
    supports_regression: ClassVar[bool] = False

    def __init__(self, terms: str | tuple[Term, ...] = "chi,chidot,chidot*|chi|") -> None:
        self.terms = terms

    # -- scikit-learn conventions ------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"
                and sig.parameters[p].kind not in (inspect.Parameter.VAR_POSITIONAL,
                                                   inspect.Parameter.VAR_KEYWORD)]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self._param_names()}

    def set_params(self, **params: Any) -> Estimator:
        valid = self._param_names()
        for k, v in params.items():
            if k not in valid:
                raise InputError(f"{type(self).__name__} has no setting '{k}'; "
                                 f"its settings are {', '.join(valid)}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    # -- work ------------------------------------------------------------------------
    def fit(self, record: RollRecord) -> Estimator:
        if not isinstance(record, RollRecord):
            raise InputError("fit() takes a RollRecord (rockid.load_record or rockid.simulate)")
        from ..checks import prepare

        terms = parse_terms(self.terms)
        self._preload()  # library imports are not the method's runtime
        start = time.perf_counter()
        record, report = prepare(record, needs_uniform=self.needs_uniform,
                                 free=not any(t.is_input for t in terms))
        result = self._fit(record, terms)
        result.runtime_s = time.perf_counter() - start
        if report.notes or report.warnings:
            result.diagnostics["checks"] = {"notes": report.notes, "warnings": report.warnings}
        result.warnings = report.warnings + result.warnings
        result.trusted = result.trusted and report.trusted
        self.result_ = result
        return self

    @property
    def params_(self):
        """The fitted coefficients (pandas Series; built on demand to keep pandas lazy)."""
        if not hasattr(self, "result_"):
            raise AttributeError("params_: call fit() first")
        return self.result_.params

    def _preload(self) -> None:
        """Import the heavy libraries the method needs (outside the timed section)."""
        return None

    @abstractmethod
    def _fit(self, record: RollRecord, terms: tuple[Term, ...]) -> Identification:
        """Identify ``terms`` from ``record``; return the result (runtime is set by fit)."""


def record_trim(record: RollRecord, terms: tuple[Term, ...], mode: str | float,
                omega0: float | None = None) -> tuple[float, float]:
    """(trim, standard error) for ``record``; none when the constant term ``1`` is a term,
    which then absorbs the offset as a parameter."""
    from ..signal import resolve_trim

    if any(t.is_constant for t in terms):
        return 0.0, 0.0
    return resolve_trim(record.t, record.chi, mode, omega0)


def _norm_ppf(p: float) -> float:
    # Acklam-free: invert erf by Newton (avoids importing scipy.stats for one number)
    x = 0.0
    for _ in range(50):
        f = 0.5 * (1 + math.erf(x / math.sqrt(2))) - p
        x -= f / (math.exp(-0.5 * x * x) / math.sqrt(2 * math.pi))
        if abs(f) < 1e-15:
            break
    return x


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)) and all(isinstance(x, float) for x in v):
        return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
    return str(v)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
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
    return obj
