"""The benchmark grid: cases, their variants, and the trials they expand to.

A *case* is a model with known coefficients and how its record is made
(initial state, step, length). A *variant* says how the record is spoiled:
white noise, AR(1) noise, outliers, quantisation (an encoder step), coarse
sampling, a short record, a start above the limit cycle, a nonzero trim, or
process noise: random forcing on chidot that drives the model itself
(:func:`process_forcing`), beside the sensor noise. A
*trial* is case x variant x estimator x seed; its noise comes from
``record_rng(case, variant, seed)`` (the one RNG policy of every study), so
every trial is reproducible on its own, in any order, on any worker.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..cases import CASES
from ..errors import InputError
from ..model import RollModel
from ..records import RollRecord

__all__ = ["DEFAULT_METHODS", "BenchCase", "Variant", "Trial", "default_variants", "quick_variants",
           "load_cases", "builtin_case", "expand", "base_config", "make_record", "clean_record",
           "white", "to_dict", "record_rng", "add_noise", "digest", "check_case_name", "CASE_NAME",
           "process", "process_forcing", "process_scale", "process_intensity"]

#: the estimators the grid scores unless told otherwise
DEFAULT_METHODS = ["bt", "ftr", "oe", "ee", "sindy"]


def digest(obj: Any) -> str:
    """A hash of everything a dataclass holds (its type and every field, nested), 16 hex digits.

    The store keys trials and tasks by it, so any change of what determines a
    result (a coefficient, a noise level that prints alike, a field added to
    ``BenchCase`` later) is a different key and is computed, never matched
    with an old row of the same name. Floats enter by ``repr`` (exact). A
    nested dataclass enters by its own digest, kept on the (frozen) instance:
    the thousand trials of a grid share a few cases and variants, each hashed
    once, so a rerun on a complete store stays fast.
    """
    cached = getattr(obj, "_digest", None)
    if cached is not None:
        return cached
    fields = {f.name: _canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    text = json.dumps({"type": type(obj).__name__, "fields": fields}, sort_keys=True,
                      default=repr)
    value = hashlib.sha256(text.encode()).hexdigest()[:16]
    with contextlib.suppress(AttributeError):  # a class with __slots__ has no room for it
        object.__setattr__(obj, "_digest", value)  # not a field: eq, repr, asdict ignore it
    return value


def _canonical(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"digest": digest(value)}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    return value


@dataclass(frozen=True)
class BenchCase:
    name: str
    terms: tuple[str, ...]
    coefficients: tuple[float, ...]
    x0: float = 0.1
    v0: float = 0.0
    dt: float = 0.01
    t_end: float = 30.0
    #: the model's trim (rad): chi'' = F(chi - trim, chidot); x0 is measured from it
    trim: float = 0.0

    @property
    def model(self) -> RollModel:
        return RollModel(list(self.terms), list(self.coefficients), self.trim)


@dataclass(frozen=True)
class Variant:
    """How the clean record is changed. ``kind``: white, ar1, outliers, quantised,
    coarse, short, above, trim, process; ``sigma`` the white (or AR marginal) noise, rad.

    ``process`` > 0 (kind ``process``) drives the model with random forcing on chidot
    of that intensity relative to the cycle (:func:`process_intensity`); ``tau`` is
    the forcing's low-pass time constant, s (0: white, band-limited at the sampling
    rate). The sensor noise ``sigma`` is added on top.
    """

    name: str
    kind: str = "white"
    sigma: float = 0.0
    phi: float = 0.0  # AR(1) coefficient
    outlier_fraction: float = 0.0
    outlier_size: float = 0.0
    step: float = 0.0  # quantisation step, rad
    dt: float | None = None  # coarse sampling
    t_end: float | None = None  # short record
    x0: float | None = None  # start elsewhere
    trim: float = 0.0
    process: float = 0.0  # process-noise intensity, relative to the cycle (kind process)
    tau: float = 0.0  # its low-pass time constant, s (0: white)

    @property
    def seeded(self) -> bool:
        """Whether seeds give different records (noise-free variants need one)."""
        return self.sigma > 0 or self.outlier_fraction > 0 or self.process > 0


@dataclass(frozen=True)
class Trial:
    case: BenchCase
    variant: Variant
    method: str
    seed: int
    #: estimator settings other than the defaults, as sorted (name, value) pairs
    options: tuple[tuple[str, Any], ...] = ()

    @property
    def label(self) -> str:
        """The estimator and its non-default settings, e.g. ``ee differentiation=cd4``."""
        return " ".join([self.method] + [f"{k}={v}" for k, v in self.options])

    @property
    def key(self) -> str:
        """The readable key (names only; the store matches rows by ``digest``)."""
        return f"{self.case.name}|{self.variant.name}|{self.label}|{self.seed}"

    @property
    def digest(self) -> str:
        """The hash of the case, variant, method, settings and seed (``digest``)."""
        return digest(self)


def white(sigma: float) -> Variant:
    return Variant(f"white {sigma:g}", "white", sigma)


def process(level: float, sigma: float, tau: float = 0.0) -> Variant:
    """Process noise of ``level`` (relative to the cycle, :func:`process_intensity`),
    white or low-pass with time constant ``tau`` s, plus white sensor noise ``sigma`` rad."""
    shape = "white" if tau == 0 else f"low-pass {tau:g} s"
    return Variant(f"process {level:g} {shape} + white {sigma:g}", "process", sigma,
                   process=level, tau=tau)


def default_variants(noise: list[float] | None = None) -> list[Variant]:
    levels = noise if noise is not None else [0.0, 0.001, 0.005, 0.01, 0.02, 0.05]
    return [white(s) for s in levels] + [
        Variant("ar1 0.01 phi 0.9", "ar1", 0.01, phi=0.9),
        Variant("outliers 1% 0.2 rad + white 0.01", "outliers", 0.01, outlier_fraction=0.01,
                outlier_size=0.2),
        Variant("quantised 0.005 rad", "quantised", 0.0, step=0.005),
        Variant("coarse dt 0.025 + white 0.01", "coarse", 0.01, dt=0.025),
        Variant("short 10 s + white 0.01", "short", 0.01, t_end=10.0),
        Variant("above the cycle x0 1.0 + white 0.01", "above", 0.01, x0=1.0),
        Variant("trim -0.24 rad + white 0.01", "trim", 0.01, trim=-0.24),
    ]


def quick_variants(noise: list[float] | None = None) -> list[Variant]:
    levels = noise if noise is not None else [0.0, 0.01, 0.05]
    return [white(s) for s in levels] + [Variant("ar1 0.01 phi 0.9", "ar1", 0.01, phi=0.9)]


def builtin_case(name: str) -> BenchCase:
    try:
        c = CASES[name]
    except KeyError:
        raise InputError(f"unknown case '{name}'; built-in: {', '.join(CASES)}, or give a "
                         "TOML file of cases") from None
    return BenchCase(name, tuple(c.model.names), tuple(float(v) for v in c.model.coefficients),
                     c.x0, c.v0, c.dt, c.t_end, float(c.model.trim))


#: what a case name may be: it names files in the report (``NAME_response.png``)
CASE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")
#: the fields of a [cases.NAME] table and their defaults (None: required)
_CASE_FIELDS: dict[str, float | None] = {"terms": None, "coefficients": None, "x0": 0.1,
                                         "v0": 0.0, "dt": 0.01, "t_end": 30.0,
                                         "trim": 0.0}


def check_case_name(name: Any, where: str = "") -> str:
    """Refuse a case name that could not be a file name in the report folder.

    Letters, digits, ``_``, ``-`` and ``.``, not starting with a dot, at most
    100 characters: no path separator can reach the file system
    (``[cases."../../escaped"]`` would otherwise write figures outside ``--out``).
    """
    if not (isinstance(name, str) and len(name) <= 100 and CASE_NAME.fullmatch(name)):
        raise InputError(f"case name {name!r}{where} is not allowed: use letters, digits, "
                         "'_', '-' and '.' (no path separators, no leading dot, at most 100)")
    return name


def load_cases(path: str | Path) -> list[BenchCase]:
    """Cases from a TOML file::

        [cases.nayfeh]
        terms = ["chi", "chidot", "chi^3", "chi^2*chidot"]
        coefficients = [-25.0, 0.3, -8.0, -3.0]
        x0 = 0.1      # optional, rad
        dt = 0.01     # optional, s
        t_end = 30.0  # optional, s
        trim = 0.0    # optional, rad: the model about chi = trim (x0 from it)

    Every field is checked before any case is simulated, each failure one
    line naming the case and the field: the name (:func:`check_case_name`),
    no unknown fields, the model (:func:`rockid.analysis.model_from_document`:
    known terms, one finite coefficient each, a moment that stays finite
    within the roll bound) and the record (:func:`rockid.checks.sampling`:
    dt > 0, t_end > dt, |x0| <= pi, at most ``checks.MAX_SAMPLES`` samples).
    """
    from ..analysis import model_from_document
    from ..checks import sampling
    from ..records import read_input

    try:
        data = tomllib.loads(read_input(path, "case"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path} is not valid TOML: {' '.join(str(exc).split())}") from None
    cases = data.get("cases")
    if cases is not None and not isinstance(cases, dict):
        raise InputError(f"{path}: 'cases' must be tables [cases.NAME], got "
                         f"{type(cases).__name__} {cases!r:.40}")
    out = []
    for name, spec in (cases or {}).items():
        check_case_name(name, f" in {path}")
        if name in CASES:
            raise InputError(f"case '{name}' in {path} has the name of a built-in case; name "
                             "yours differently (the report and the store tell cases by name)")
        where = f"case '{name}' in {path}"
        if not isinstance(spec, dict):
            raise InputError(f"{where} must be a table ([cases.{name}] with terms and "
                             "coefficients)")
        unknown = sorted(set(spec) - set(_CASE_FIELDS))
        if unknown:
            raise InputError(f"{where}: unknown field(s) {', '.join(unknown)}; the fields are "
                             f"{', '.join(_CASE_FIELDS)}")
        missing = [k for k, v in _CASE_FIELDS.items() if v is None and k not in spec]
        if missing:
            raise InputError(f"{where} needs {' and '.join(missing)}")
        model = model_from_document({"terms": spec["terms"],
                                     "coefficients": spec["coefficients"]}, where)
        rec = {k: spec.get(k, v) for k, v in _CASE_FIELDS.items() if v is not None}
        trim = rec.pop("trim")
        sampling(**rec, where=f"{where}: ", raise_with=None)
        if not (isinstance(trim, (int, float)) and not isinstance(trim, bool)
                and math.isfinite(trim) and abs(trim) <= math.pi):
            raise InputError(f"{where}: trim = {trim!r:.40}; give a number of rad within "
                             "+-pi")
        out.append(BenchCase(name, tuple(model.names),
                             tuple(float(c) for c in model.coefficients),
                             *(float(rec[k]) for k in ("x0", "v0", "dt", "t_end")),
                             float(trim)))
    if not out:
        raise InputError(f"{path} defines no [cases.NAME] tables")
    return out


def expand(cases: list[BenchCase], variants: list[Variant], methods: list[str],
           seeds: int) -> list[Trial]:
    trials = []
    for case in cases:
        for var in variants:
            for method in methods:
                for seed in range(seeds if var.seeded else 1):
                    trials.append(Trial(case, var, method, seed))
    return trials


def base_config(case: BenchCase, var: Variant) -> tuple[float, float, float, float]:
    """(dt, t_end, x0, v0) of a case's record under a variant: the variant's where it sets them."""
    return (var.dt or case.dt, var.t_end or case.t_end,
            case.x0 if var.x0 is None else var.x0, case.v0)


_CLEAN: dict[tuple, RollRecord] = {}


def clean_record(case: BenchCase, var: Variant) -> RollRecord:
    """The noise-free record of a case under a variant's sampling (cached per process)."""
    key = (case, base_config(case, var))
    if key not in _CLEAN:
        dt, t_end, x0, v0 = base_config(case, var)
        _CLEAN[key] = case.model.simulate(t_end=t_end, dt=dt, x0=x0, v0=v0)
    return _CLEAN[key]


def record_rng(case: str, variant: str, seed: int) -> np.random.Generator:
    """The generator of one record's noise: the one RNG policy of every study.

    Seeded by numpy's ``SeedSequence`` from a hash of (case, variant, seed
    index), so a record is reproducible on its own, on any worker, in any
    order. The study is deliberately not part of it: every study that asks for
    delta80 / white 0.01 / seed 3 gets the same record, so studies agree trial
    by trial where they overlap (the baselines' first 20 seeds are the grid's
    records) instead of quoting two numbers from two samples.
    """
    digest = hashlib.sha256(f"{case}|{variant}|{seed}".encode()).digest()
    return np.random.default_rng(np.random.SeedSequence(
        [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]))


def add_noise(chi: np.ndarray, var: Variant, rng: np.random.Generator) -> np.ndarray:
    """``chi`` spoiled as the variant says (noise, outliers, quantisation, trim)."""
    chi = chi.copy()
    n = chi.size
    if var.kind == "ar1":
        e = rng.normal(0.0, var.sigma * np.sqrt(1 - var.phi**2), n + 500)
        ar = np.empty_like(e)
        ar[0] = e[0] / np.sqrt(1 - var.phi**2)
        for i in range(1, e.size):
            ar[i] = var.phi * ar[i - 1] + e[i]
        chi = chi + ar[500:]
    elif var.sigma > 0:
        chi = chi + rng.normal(0.0, var.sigma, n)
    if var.outlier_fraction > 0:
        k = max(1, int(round(var.outlier_fraction * n)))
        idx = rng.choice(n, size=k, replace=False)
        chi[idx] += rng.choice([-1.0, 1.0], size=k) * var.outlier_size
    if var.step > 0:
        chi = np.round(chi / var.step) * var.step
    return chi + var.trim


_SCALES: dict[tuple, tuple[float, float]] = {}


def process_scale(case: BenchCase) -> tuple[float, float]:
    """(chidot amplitude, omega) of the case's limit cycle (first-harmonic balance:
    the chidot amplitude is a omega); a case without a cycle: |x0| and the linear
    part's frequency. Cached per process."""
    key = (case.terms, case.coefficients)
    if key not in _SCALES:
        from .. import dynamics

        lc = case.model.limit_cycle(method="harmonic")
        if lc is not None:
            _SCALES[key] = (float(lc.amplitude * lc.omega), float(lc.omega))
        else:
            E = dynamics.exponents(case.model.terms)
            omega = dynamics.frequency_bound(E, np.asarray(case.coefficients, float))
            _SCALES[key] = (abs(case.x0) * omega, omega)
    return _SCALES[key]


def process_intensity(case: BenchCase, level: float) -> float:
    """The intensity q (rad^2/s^3) of the forcing w on chidot at ``level``:
    q = (level * A_v)^2 / T, A_v the cycle's chidot amplitude and T its period, so
    that over one period the forcing alone moves chidot by ``level`` * A_v (rms):
    E[(int_0^T w dt)^2] = q T."""
    amp, omega = process_scale(case)
    return (level * amp) ** 2 * omega / (2 * math.pi)


def process_forcing(case: BenchCase, var: Variant, t: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray:
    """Samples of the random forcing w(t) on chidot (rad/s^2) on the grid ``t`` (uniform).

    White: independent normal samples of variance q / dt, held first-order between
    samples by the kernel (band-limited at the sampling rate; the integral over
    many samples has variance q per second, as continuous white noise of intensity
    q). Low-pass: the Ornstein–Uhlenbeck process w' = -w / tau + xi / tau with xi
    white of intensity q, sampled exactly (w_{k+1} = a w_k + sqrt(1 - a^2) s e_k,
    a = exp(-dt / tau), stationary variance s^2 = q / (2 tau)): the same
    intensity at low frequency, rolled off above 1 / tau rad/s.
    """
    q = process_intensity(case, var.process)
    dt = float(t[1] - t[0])
    e = rng.standard_normal(t.size)
    if var.tau <= 0:
        return e * math.sqrt(q / dt)
    a = math.exp(-dt / var.tau)
    s = math.sqrt(q / (2 * var.tau))
    w = np.empty(t.size)
    w[0] = s * e[0]  # from the stationary distribution
    b = s * math.sqrt(1 - a * a)
    for k in range(1, t.size):
        w[k] = a * w[k - 1] + b * e[k]
    return w


def _driven_chi(case: BenchCase, var: Variant, clean: RollRecord,
                rng: np.random.Generator) -> np.ndarray:
    """chi of the case's model driven by the process forcing (trim included), through
    the kernel with the forcing as an extra input term u of coefficient 1."""
    from .. import dynamics

    model = case.model
    if model.needs_input:
        raise InputError(f"case '{case.name}' has an input term; the process variant drives "
                         "the model through the input and needs a free model")
    dt, _, x0, v0 = base_config(case, var)
    w = process_forcing(case, var, clean.t, rng)
    E = np.vstack([dynamics.exponents(model.terms), [[0, 0, 0, 0, 1]]])
    coef = np.append(np.asarray(model.coefficients, float), 1.0)
    traj = dynamics.simulate(E, coef, clean.t, x0, v0, w)
    return traj.x + model.trim


def make_record(case: BenchCase, var: Variant, seed: int) -> tuple[RollRecord, RollRecord]:
    """(spoiled record, clean record) for one trial. For process noise the clean record
    is the model's deterministic response (the reference of a model's fit), and the
    spoiled one its response to the forcing plus the sensor noise; the forcing is drawn
    first from the trial's one generator (``record_rng``), then the sensor noise."""
    clean = clean_record(case, var)
    rng = record_rng(case.name, var.name, seed)
    base = clean.chi if var.kind != "process" else _driven_chi(case, var, clean, rng)
    chi = add_noise(base, var, rng)
    meta = {"case": case.name, "variant": var.name, "seed": seed}
    return RollRecord(clean.t.copy(), chi, None, meta, check_units=False), clean


def to_dict(obj: Any) -> dict[str, Any]:
    return asdict(obj)


