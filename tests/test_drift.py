"""The drift test of a single free run's residuals (rockid.drift; bt exact and oe).

Truth: the F null distribution of a Gauss-Newton residual under white noise
(a linear regression, exactly), a random walk's power in the low modes, and
process-noise records of delta80 (the process study's forcing) against
sensor-noise records of the same model.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom, kstest

from rockid.bench.grid import builtin_case, make_record, process
from rockid.drift import DRIFT_LEVEL, _cosines, demodulated_drift, drift_test
from rockid.estimators import get_estimator

NAMES = {0: "a", 1: "b"}


def _regression(rng, n=120, p=5):
    J = rng.standard_normal((n, p))
    e = rng.standard_normal(n) * 0.3  # any scale: the F ratio does not need it
    r = e - J @ np.linalg.lstsq(J, e, rcond=None)[0]
    return r, J


def test_null_distribution_exact_on_a_regression():
    """Residuals of a least-squares fit with white noise: p uniform (KS), the count
    below 0.05 within its binomial 99.9 % bounds."""
    rng = np.random.default_rng(1)
    groups = np.tile([0, 1], 60)
    ps = []
    for _ in range(400):
        r, J = _regression(rng)
        ps.append(drift_test(r, J, groups, NAMES).p)
    ps = np.array(ps)
    assert kstest(ps, "uniform").pvalue > 1e-3
    lo, hi = binom.ppf([0.0005, 0.9995], ps.size, 0.05)
    assert lo <= np.sum(ps < 0.05) <= hi


def test_random_walk_is_caught_and_alternating_signs_are_undone():
    """A random walk added to one group gives a tiny p; the same walk with alternating
    signs (a signed feature's amplitude drift) is caught only with ``signs``."""
    rng = np.random.default_rng(2)
    groups = np.tile([0, 1], 60)
    r, J = _regression(rng)
    walk = np.cumsum(rng.standard_normal(60)) * 0.3
    drifted = r.copy()
    drifted[groups == 1] += walk
    drifted -= J @ np.linalg.lstsq(J, drifted, rcond=None)[0]
    test = drift_test(drifted, J, groups, NAMES)
    assert test.p < 1e-6 and test.worst() == "b"
    alt = np.where(groups == 1, (-1.0) ** (np.arange(120) // 2), 1.0)
    flipped = r.copy()
    flipped[groups == 1] += walk * alt[groups == 1]
    flipped -= J @ np.linalg.lstsq(J, flipped, rcond=None)[0]
    assert drift_test(flipped, J, groups, NAMES, signs=alt).p < 1e-6
    assert drift_test(flipped, J, groups, NAMES).p > 0.01


def test_cosines_orthonormal():
    C = _cosines(37, 6)
    assert np.allclose(C.T @ C, np.eye(6), atol=1e-12)


def test_demodulation_null_of_a_linear_output_fit():
    """A damped sinusoid's output-error fit linearised: the residual (I - H) e of white
    noise on the samples, H from sensitivities; the demodulated test's p uniform."""
    rng = np.random.default_rng(3)
    t = np.arange(1500) * 0.01
    w = 2 * np.pi / 1.2
    x = np.exp(0.02 * t) * np.cos(w * t)
    v = np.gradient(x, t)
    # sensitivities of amplitude, phase, frequency and growth of x
    S = np.column_stack([x, v, t * v, t * x])
    ps = []
    for _ in range(200):
        e = 0.01 * rng.standard_normal(t.size)
        r = e - S @ np.linalg.lstsq(S, e, rcond=None)[0]
        ps.append(demodulated_drift(r, S, x, v, 60).p)
    assert kstest(np.array(ps), "uniform").pvalue > 1e-3


CASE = builtin_case("delta80")
TERMS = ",".join(CASE.terms)


@pytest.mark.parametrize("method", ["bt", "oe"])
def test_process_noise_record_untrusted_with_the_drift_reason(method):
    """Seed 7 at L = 0.03 (white forcing): bt's own self-check passes it, oe trusted it
    before (with D1 biased by several of its standard errors); now both refuse it."""
    rec, _ = make_record(CASE, process(0.03, 0.005), 7)
    res = get_estimator(method, terms=TERMS).fit(rec).result_
    assert not res.trusted
    why = [w for w in res.warnings if "drift" in w]
    assert why and "use fem" in why[0] and "process noise" in why[0]


@pytest.mark.parametrize("method", ["bt", "oe"])
def test_sensor_noise_records_stay_trusted_and_p_not_piled_at_zero(method):
    """40 sensor-noise records of the same model: every one trusted, the drift p-values
    uniform (KS at a loose level) and the count below 0.05 within binomial bounds."""
    ps = []
    for seed in range(40):
        rec, _ = make_record(CASE, process(0.0, 0.005), seed)
        res = get_estimator(method, terms=TERMS).fit(rec).result_
        assert res.trusted, res.warnings
        d = (res.diagnostics.get("self_check") or {}).get("drift") or res.diagnostics["drift"]
        ps.append(d["p"])
    ps = np.array(ps)
    assert np.all(ps >= DRIFT_LEVEL)
    assert kstest(ps, "uniform").pvalue > 1e-3
    assert np.sum(ps < 0.05) <= binom.ppf(0.999, ps.size, 0.05)


def test_joint_oe_fit_refuses_a_drifting_record_and_names_it():
    """oe over two records (the shared coefficients absorb from both): two sensor-noise
    records stay trusted; a process-noise record beside one is refused by name."""
    clean = [make_record(CASE, process(0.0, 0.005), s)[0] for s in (0, 1)]
    res = get_estimator("oe", terms=TERMS).fit_records(clean).result_
    assert res.trusted and res.diagnostics["drift"]["p"] >= DRIFT_LEVEL
    mixed = [clean[0], make_record(CASE, process(0.03, 0.005), 7)[0]]
    res = get_estimator("oe", terms=TERMS).fit_records(mixed).result_
    assert not res.trusted
    why = [w for w in res.warnings if "drift" in w]
    assert why and "record 2" in why[0] and "use fem" in why[0]
