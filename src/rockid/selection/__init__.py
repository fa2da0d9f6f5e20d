"""Model-structure selection: stepwise regression and the degree table of Eq. (32).

One job a file:

- ``search``: the stepwise algorithm on X, y and the column names (it imports
  no estimator): entry and removal by partial F, the predicted square error,
  the alternatives that fit as well (:func:`stepwise`, :class:`Selection`).
- ``orchestrate``: :func:`select`, which regression is searched (the
  selector's choice across the estimators, ``method=None``) and the checks
  the choice then faces; :func:`degree_table` on the same regression.
- ``validation``: the choice simulated on the record against the model of
  every candidate (:func:`validate`), whether it holds the record's limit
  cycle (:func:`holds_cycle`), and the verdict (trusted, warnings).
- ``arbiter``: output error decides the terms the regression left in doubt.
- ``degree``: the paper's Table 2 rows (:func:`degree_table_text`).
- ``shares``: each term's share of the moment on the record's state.

After stepping (:func:`select`):

- **alternatives**: candidate sets that fit as well as the chosen one, each
  with the reason. A candidate k outside the model whose estimate is
  correlated beyond :data:`~rockid.identifiability.CORRELATION_LIMIT` with a
  term j inside, in the model with k added, is confounded with j: where
  neither j nor k is significant beside the other, the model with j replaced
  by k is an alternative; where k is not significant beside j, the model with
  k added is one (the record cannot say whether k is there). A structure with
  alternatives is not determined by the record: the selection is untrusted
  and names them. The choice among them is the PSE's (the least), said so.
- **validation by simulation**: the chosen model (its regression
  coefficients) and the model of every usable candidate are simulated on the
  record in segments (:func:`rockid.adequacy.segment_simulation`, the judge
  every result's adequacy uses); the chosen one must miss the record by at
  most :data:`VALIDATION_RATIO` times the full model's miss plus the noise.
  A record that grows or decays into a limit cycle must be held by the
  chosen model: run on from the record's last extremum it must keep that
  amplitude (:func:`holds_cycle`).
- **the output-error arbiter** (with the default selector): the candidates the
  chosen regression left in doubt are added one at a time and fitted by oe, at
  the Cramér–Rao bound; its likelihood-ratio F decides
  (:func:`~rockid.selection.arbiter.oe_arbiter`).
- **the selector chooses itself** (``method=None``): ftr's regression first
  (closest to the Cramér–Rao bound), then ee's and bt's, where ftr's choice
  fails its validation or is not determined; the output says which and why.
"""

from __future__ import annotations

from .arbiter import (
    ARBITER_F,
    ARBITER_LOW,
    ARBITER_NFEV,
    ARBITER_RESOLUTION,
    ARBITER_SCREEN,
    ARBITER_TERMS,
)
from .degree import degree_table_text
from .orchestrate import AUTO_ORDER, degree_table, select
from .search import Selection, Step, screen, selected_terms, stepwise
from .validation import (
    CYCLE_RUN,
    CYCLE_TOLERANCE,
    NOISE_SHARE_LIMIT,
    PRECISION,
    VALIDATION_RATIO,
    YARDSTICK_NRMSE,
    holds_cycle,
    validate,
)

__all__ = ["AUTO_ORDER", "PRECISION", "Step", "Selection", "VALIDATION_RATIO", "YARDSTICK_NRMSE",
           "ARBITER_F", "ARBITER_LOW", "ARBITER_NFEV", "ARBITER_RESOLUTION", "ARBITER_SCREEN",
           "ARBITER_TERMS", "CYCLE_RUN", "CYCLE_TOLERANCE", "NOISE_SHARE_LIMIT",
           "degree_table", "degree_table_text", "holds_cycle", "screen", "select",
           "selected_terms", "stepwise", "validate"]
