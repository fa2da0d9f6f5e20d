"""Each term's share of the moment, in time on the record's smoothed state.

What the share rule weighs the terms on (:func:`time_columns`): a term's
values along the measured motion, not in the rows of a method's regression
(in ftr's weighted frequency rows a term whose motion lives at DC and
2 omega is a small share of the rows although it is 5-10 % of the moment).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..terms import Term, parse_terms

if TYPE_CHECKING:
    from ..prepare import PreparedRecord

__all__ = ["time_columns", "term_shares", "moment_rms"]


def time_columns(prepared: PreparedRecord, terms: tuple[Term, ...], trim: float,
                 n_nuisance: int) -> np.ndarray:
    """Each term's values in time on the (smoothed) measured state about the trim, and
    zero columns for the nuisance ones: what the share rule weighs terms on."""
    from ..derivatives import smoothed_state

    xs, xd, _ = smoothed_state(prepared.chi, prepared.omega0, prepared.dt)
    cols = [t.evaluate(xs - trim, xd, prepared.u) for t in terms]
    cols += [np.zeros_like(xs)] * n_nuisance
    return np.column_stack(cols)


def term_shares(prepared: PreparedRecord, names: list[str], coef: list[float],
                trim: float, total: float | None = None) -> np.ndarray:
    """Each term's share of the moment (rms of D_j term_j over rms of the sum, or over
    ``total``) in time on the record's smoothed state."""
    S = time_columns(prepared, parse_terms(names), trim, 0)
    parts = S * np.asarray(coef)
    if total is None:
        total = math.sqrt(float(np.mean(parts.sum(axis=1) ** 2)))
    return np.sqrt(np.mean(parts**2, axis=0)) / (total or 1.0)


def moment_rms(prepared: PreparedRecord, names: list[str], coef: list[float],
               trim: float) -> float:
    """The rms of the model's moment sum D_j term_j in time on the record."""
    S = time_columns(prepared, parse_terms(names), trim, 0)
    return math.sqrt(float(np.mean((S @ np.asarray(coef)) ** 2)))

