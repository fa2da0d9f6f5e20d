"""The paper's Table 2 on one estimator's regression: D1, D2 and the LSE per degree.

``degree_table`` (a record and a method) is ``orchestrate``'s, beside ``select``:
both resolve the method's regression the same way.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..terms import poly_terms
from .search import fit_columns, screen

if TYPE_CHECKING:
    from ..estimators.base import Estimator
    from ..prepare import PreparedRecord

__all__ = ["degree_rows", "degree_table_text"]


def degree_rows(est: Estimator, prepared: PreparedRecord,
                max_degree: int) -> list[dict[str, Any]]:
    from ..progress import track

    rows = []
    cells = [(with_abs, deg) for with_abs in (True, False) for deg in range(1, max_degree + 1)]
    for with_abs, deg in track(cells, len(cells), "degree table", "fits"):
        terms = poly_terms(deg, with_abs)
        reg = est.build_regression(prepared, terms)
        X, y = reg.X, reg.y
        # the nuisance columns (ftr's end terms c0 + c1 j w) stay in the fit, as in
        # select(): without them the end effects leak into D2, D3
        names = list(reg.names) + list(reg.nuisance)
        usable, aside = screen(X, names)
        fit = fit_columns(X, y, usable)
        coef = {names[j]: float(c) for j, c in zip(usable, fit["coef"])}
        usable = [j for j in usable if names[j] not in reg.nuisance]
        rows.append({"degree": deg, "with_abs": with_abs, "D1": coef.get("chi"),
                     "D2": coef.get("chidot"), "D3": coef.get("chidot*|chi|"),
                     "lse": fit["rss"] / y.size, "n_terms": len(usable),
                     "left_out": [a["term"] for a in aside]})
    return rows


def degree_table_text(rows: list[dict[str, Any]]) -> str:
    """The degree table (the paper's Table 2) as text: one row per degree and form."""
    def num(v: Any) -> str:
        return f"{v:12.5g}" if v is not None else f"{'-':>12}"

    lines = [f"{'degree':>6} {'|chi| term':>10} {'D1':>12} {'D2':>12} {'D3':>12} "
             f"{'LSE':>12} {'terms':>5}  left out"]
    for r in rows:
        lines.append(f"{r['degree']:>6} {'with' if r['with_abs'] else 'without':>10} "
                     f"{num(r['D1'])} {num(r['D2'])} {num(r['D3'])} {num(r['lse'])} "
                     f"{r['n_terms']:>5}  {', '.join(r['left_out']) or '-'}")
    return "\n".join(lines)

