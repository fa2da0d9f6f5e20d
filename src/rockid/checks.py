"""Checks a record passes before any estimator sees it.

Each failed check is either a :class:`RecordError` with one line that names the
problem and the way out, or a warning that travels with the result (and makes
the command line exit 1 where the answer should not be trusted):

- uneven sampling or dropped samples: resampled onto a uniform grid (cubic
  spline) when the method needs one, and said so; a gap of more than
  ``max_gap`` samples is refused;
- saturation (flat tops far longer than the sensor's quantisation explains):
  refused;
- no oscillation, or fewer than 3 cycles, in a free record: refused;
- a drifting mean: a warning, the result untrusted.

NaN/inf, unsorted and repeated time stamps, missing columns and degrees
given as radians are refused when the record is built (:mod:`rockid.records`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import RecordError
from .records import RollRecord
from .signal import dominant_omega

__all__ = ["CheckReport", "prepare", "resample_uniform"]

MIN_CYCLES = 3.0


@dataclass
class CheckReport:
    notes: list[str] = field(default_factory=list)  # what was done (resampled, ...)
    warnings: list[str] = field(default_factory=list)  # what may make the answer wrong
    trusted: bool = True


def resample_uniform(record: RollRecord, dt: float | None = None) -> RollRecord:
    """The record on a uniform grid of step ``dt`` (default: the median step), cubic spline."""
    from scipy.interpolate import CubicSpline

    dt = dt or record.dt
    n = int(math.floor((record.t[-1] - record.t[0]) / dt + 1e-9)) + 1
    t = record.t[0] + dt * np.arange(n)
    chi = CubicSpline(record.t, record.chi)(t)
    u = None if record.u is None else np.interp(t, record.t, record.u)
    meta = dict(record.metadata)
    meta["resampled_from"] = record.n
    return RollRecord(t, chi, u, meta, check_units=False)


def prepare(record: RollRecord, *, needs_uniform: bool, free: bool,
            max_gap: int = 10) -> tuple[RollRecord, CheckReport]:
    """Run the checks; returns the record to use (maybe resampled) and the report."""
    rep = CheckReport()
    if not record.is_uniform:
        step = np.diff(record.t)
        dt = float(np.median(step))
        gaps = step / dt
        worst = int(np.argmax(gaps))
        if gaps[worst] > max_gap + 1:
            raise RecordError(f"the record has a gap of {step[worst]:.4g} s (about "
                              f"{gaps[worst] - 1:.0f} missing samples) at t={record.t[worst]:.4g} "
                              f"s; gaps over {max_gap} samples are not interpolated: cut the "
                              "record there and identify the parts")
        if needs_uniform:
            missing = int(np.sum(np.round(gaps) - 1).clip(0))
            record = resample_uniform(record, dt)
            rep.notes.append(f"uneven sampling ({missing} missing samples, steps "
                             f"{step.min():.3g}-{step.max():.3g} s): resampled onto a uniform "
                             f"{dt:.4g} s grid by cubic spline")
    if free:
        _oscillation_checks(record, rep)
    return record, rep


def _oscillation_checks(record: RollRecord, rep: CheckReport) -> None:
    t, x = record.t, record.chi
    omega0, share = dominant_omega(t, x)
    if not omega0 > 0 or share < 0.2:
        raise RecordError(f"the record does not oscillate: its dominant frequency holds only "
                          f"{100 * share:.0f}% of the power; rockid identifies oscillations "
                          "(wing rock, body rock, forced responses with an input u)")
    cycles = record.duration * omega0 / (2 * math.pi)
    if cycles < MIN_CYCLES:
        raise RecordError(f"the record holds only {cycles:.1f} oscillation cycles at "
                          f"{omega0:.3g} rad/s; at least {MIN_CYCLES:g} are needed: give a "
                          "longer record")
    _saturation(record, omega0)
    _drift(record, omega0, rep)


def _saturation(record: RollRecord, omega0: float) -> None:
    x = record.chi
    d = np.abs(np.diff(x))
    nz = d[d > 0]
    quantum = float(np.percentile(nz, 5)) if nz.size else 0.0
    amp = 0.5 * float(np.ptp(x))
    if amp <= 0:
        return
    # samples a smooth peak spends within one quantum of its top
    expected = 2 * math.sqrt(2 * max(quantum, 1e-12) / (amp * omega0**2)) / record.dt + 2
    for level, name in ((x.max(), "maximum"), (x.min(), "minimum")):
        at = np.abs(x - level) <= 1e-12 * max(1.0, abs(level))
        edges = np.diff(np.concatenate(([0], at.astype(np.int8), [0])))
        starts = np.flatnonzero(edges == 1)
        lengths = np.flatnonzero(edges == -1) - starts
        k = int(np.argmax(lengths))
        longest, best_start = int(lengths[k]), int(starts[k])
        if longest >= max(5, 3 * expected):
            raise RecordError(f"the roll angle stays at its {name} {level:.4g} rad for {longest} "
                              f"samples from t={record.t[best_start]:.4g} s: the record looks "
                              "saturated (clipped); cut the clipped cycles or re-record with a "
                              "wider range")


def _drift(record: RollRecord, omega0: float, rep: CheckReport) -> None:
    """A trend in the one-period moving mean (a fixed trim has none)."""
    x = record.chi
    period = int(round(2 * math.pi / omega0 / record.dt))
    if period < 2 or x.size < 3 * period:
        return
    cs = np.concatenate(([0.0], np.cumsum(x)))
    mean = (cs[period:] - cs[:-period]) / period
    tm = record.t[: mean.size] + 0.5 * period * record.dt
    slope, icpt = np.polyfit(tm, mean, 1)
    drift = slope * record.duration
    # a moving mean of a growing or decaying wave wobbles by a fraction of its
    # amplitude change; a trend must stand out of that and of 5 % of the amplitude
    wobble = float(np.std(mean - (slope * tm + icpt)))
    amp = 0.5 * float(np.ptp(x))
    if abs(drift) > max(3 * wobble, 0.05 * amp):
        rep.trusted = False
        rep.warnings.append(f"the oscillation's mean drifts by {drift:+.3g} rad over the "
                            "record; the models assume a fixed trim: detrend the record or "
                            "identify shorter windows")
