"""Validation of a chosen structure: by simulation, and whether it holds the cycle.

The chosen model (its regression coefficients) and the model of every usable
candidate are simulated on the record in segments
(:func:`rockid.adequacy.segment_simulation`, the judge every result's adequacy
uses); the chosen one must miss the record by at most :data:`VALIDATION_RATIO`
times the full model's miss plus the noise. A record that grows or decays into
a limit cycle must be held by the chosen model: run on from the record's last
extremum it must keep that amplitude (:func:`holds_cycle`). :func:`verdict`
turns the validation and the alternatives into ``trusted`` and the warnings.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..prepare import PreparedRecord
    from .search import Selection

__all__ = ["VALIDATION_RATIO", "NOISE_SHARE_LIMIT", "PRECISION", "YARDSTICK_NRMSE",
           "CYCLE_RUN", "CYCLE_TOLERANCE", "validate", "verdict", "judge_cycle",
           "simulation_miss", "holds_cycle"]

#: the chosen model may miss the record (segment simulation rms) by at most this times
#: the miss of the model of every usable candidate, plus the noise level
VALIDATION_RATIO = 1.5
#: a record whose noise level is this share of its rms or more is noise: nothing validates
NOISE_SHARE_LIMIT = 0.5
#: the share of the record's rms a clean record's miss may have (rounding, the
#: methods' own small errors)
PRECISION = 1e-3
#: the full model's miss (beyond the noise), as a share of the record's rms, up to which
#: it is a yardstick for the chosen one (ftr's full model on the Nayfeh-Elzebda-Mook
#: record at noise 0.002 misses by 4 % and accepted a model without chi*chidot^2)
YARDSTICK_NRMSE = 0.01
#: a model holds the record's limit cycle when, run on for CYCLE_RUN cycles from the
#: record's last extremum, its last extremum is within CYCLE_TOLERANCE of the record's
CYCLE_RUN = 10
CYCLE_TOLERANCE = 0.1


def verdict(sel: Selection) -> None:
    """trusted and warnings from the alternatives and the validation."""
    sel.warnings = []
    if sel.alternatives:
        sel.warnings.append(
            f"the record does not determine the structure: {len(sel.alternatives)} "
            "alternative(s) fit as well (" + "; ".join(
                f"{', '.join(a['terms'])}: {a['why']}" for a in sel.alternatives) + ")")
    if sel.validation is not None and not sel.validation["passed"]:
        sel.warnings.append(sel.validation["message"])
    sel.trusted = not sel.warnings


def validate(prepared: PreparedRecord, terms: list[str], coefficients: dict[str, float],
             full: dict[str, float], trim: float) -> dict[str, Any]:
    """The chosen model against the record and against the model of every candidate.

    Both are simulated on the record in segments from the record's own states
    (:func:`rockid.adequacy.segment_simulation`); the chosen model passes when
    its rms miss is what the noise explains (``NOISE_RATIO_LIMIT`` times the
    noise, plus :data:`PRECISION` of the record's rms), or at most
    :data:`VALIDATION_RATIO` times the full model's plus the noise where the
    full model (which nests the truth) itself reproduces the record to within
    :data:`YARDSTICK_NRMSE` (a method's own error on a clean record: ee's
    derivatives), and when it holds the record's limit cycle
    (:func:`holds_cycle`). A model with an input term is not simulated.
    """
    from ..adequacy import NOISE_RATIO_LIMIT
    from ..model import RollModel

    rec = prepared.record
    noise = float(prepared.noise)
    out: dict[str, Any] = {"passed": True, "rms": None, "rms_full": None, "noise_std": noise,
                           "holds_cycle": None, "message": None, "summary": "not simulated"}
    model = RollModel(terms, [coefficients[t] for t in terms], trim=trim)
    if model.needs_input or not prepared.omega0 > 0:
        # not validated is not trusted (a forced model or a record without a frequency)
        out.update(passed=False, unvalidatable=True,
                   message="the selected model could not be validated by "
                   "simulation (a forced model, or no oscillation frequency)")
        return out

    rms = simulation_miss(prepared, terms, [coefficients[t] for t in terms], trim)
    if math.isnan(rms):
        out.update(passed=False, unvalidatable=True,
                   summary="the record is too short to simulate a segment",
                   message="the selected model could not be validated by simulation: the "
                   "record is too short to simulate a segment of two cycles")
        return out
    rms_full = simulation_miss(prepared, list(full), list(full.values()), trim)
    scale = float(np.sqrt(np.mean((rec.chi - trim) ** 2)))
    if not noise < NOISE_SHARE_LIMIT * scale:
        out.update(passed=False, rms=rms, rms_full=rms_full, unvalidatable=True,
                   summary=f"the record's noise ({noise:.2g} rad) is {noise / scale:.0%} of "
                   "its rms", message="the selected model could not be validated: the "
                   f"record's noise level ({noise:.2g} rad) is {noise / scale:.0%} of its "
                   "rms, no model's simulation can be told from another's")
        return out
    # what the noise explains (a correct model's segments miss by 1.1-1.4x the noise,
    # adequacy's calibration), with a floor for rounding and a method's own error on a
    # clean record
    explained = NOISE_RATIO_LIMIT * noise + PRECISION * scale
    # the full model is a yardstick only where it reproduces the record itself
    yardstick = rms_full if rms_full <= explained + YARDSTICK_NRMSE * scale else None
    allowed = max(explained, VALIDATION_RATIO * yardstick + noise if yardstick is not None
                  else 0.0)
    out.update(rms=rms, rms_full=rms_full, allowed=allowed)
    out["summary"] = (f"segment simulation misses the record by {rms:.3g} rad rms (allowed "
                      f"{allowed:.3g}); all {len(full)} candidates by {rms_full:.3g}; noise "
                      f"{noise:.2g}")
    if not rms <= allowed:
        out["passed"] = False
        out["message"] = (f"the selected model misses the record in simulation by {rms:.3g} "
                          f"rad rms, more than the noise ({noise:.2g}) explains"
                          + (f" and than the model of all {len(full)} candidates "
                             f"({rms_full:.3g})" if yardstick is not None else "")
                          + ": it lacks a term the record shows (or this method's "
                          "regression cannot see it); try another method (--method) or more "
                          "candidates")
    judge_cycle(out, prepared, model)
    return out


def judge_cycle(validation: dict[str, Any], prepared: PreparedRecord, model: Any) -> None:
    """Add :func:`holds_cycle`'s test to a ``validation`` (in place): its
    ``holds_cycle`` and summary, and a failure with the reason where the model does not
    keep the record's limit cycle. A record that ends in no cycle leaves it as it is."""
    cycle = holds_cycle(prepared, model)
    if cycle is not None:
        validation["holds_cycle"] = cycle["held"]
        validation["summary"] += "; " + cycle["summary"]
        if not cycle["held"]:
            validation["passed"] = False
            validation["message"] = "; ".join(m for m in (validation["message"],
                                                          cycle["summary"]) if m)


def simulation_miss(prepared: PreparedRecord, terms: list[str], coefficients: list[float],
                    trim: float) -> float:
    """The rms miss of the model's segment simulation on the record (rad; inf where it
    diverges, nan where the record holds no segment)."""
    from ..adequacy import segment_simulation
    from ..model import RollModel

    rec = prepared.record
    got = segment_simulation(RollModel(terms, coefficients, trim=trim), rec.t, rec.chi,
                             prepared.omega0)
    if got is None:
        return math.nan
    sim, covered = got
    e = rec.chi[covered] - sim[covered]
    return float(np.sqrt(np.mean(e**2))) if np.all(np.isfinite(e)) else math.inf


def holds_cycle(prepared: PreparedRecord, model: Any) -> dict[str, Any] | None:
    """Whether ``model`` keeps the limit cycle the record ends in; None when the record
    does not end in one (its last fifth of extrema varies by more than
    :data:`~rockid.identifiability.ONE_AMPLITUDE_SPREAD`).

    The model is run on from the record's last extremum for :data:`CYCLE_RUN`
    cycles (the compiled kernel's extremum finder); its last extremum must be
    within :data:`CYCLE_TOLERANCE` of the record's cycle amplitude. A model
    without that cycle (linear, unstable or over-damped at that amplitude)
    decays from it or grows away.
    """
    from .. import dynamics
    from ..identifiability import ONE_AMPLITUDE_SPREAD

    ext = prepared.extrema()
    if ext.n < 10:
        return None
    mags = np.abs(ext.x - model.trim)
    tail = mags[-max(4, ext.n // 5):]
    amp = float(np.mean(tail))
    if not amp > 0 or float(np.ptp(tail)) / amp > ONE_AMPLITUDE_SPREAD:
        return None
    period = 2 * math.pi / prepared.omega0
    run = dynamics.extrema(model.terms, model.coefficients, float(ext.x[-1] - model.trim), 0.0,
                           (0.0, CYCLE_RUN * period), stop_abs=50.0 * amp,
                           max_steps=2000 * CYCLE_RUN)
    if run.status in (1, 3) or run.t.size < 4:
        held, end = False, math.inf
    else:
        end = float(np.mean(np.abs(run.x[-2:])))
        held = abs(end - amp) <= CYCLE_TOLERANCE * amp
    if held:
        summary = f"holds the record's limit cycle (amplitude {amp:.3g} rad)"
    elif math.isfinite(end):
        summary = (f"the selected model does not hold the record's limit cycle: run on from "
                   f"the record's end (amplitude {amp:.3g} rad) it goes to {end:.3g} rad in "
                   f"{CYCLE_RUN} cycles")
    else:
        summary = (f"the selected model does not hold the record's limit cycle of amplitude "
                   f"{amp:.3g} rad: run on from the record's end it diverges")
    return {"held": held, "amplitude": amp, "end": end, "summary": summary}

