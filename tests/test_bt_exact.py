"""bt's exact half-cycle map (order="exact", issue 15) against simulated models of known
coefficients; the first-order path (order=1, the paper's) stays as it was."""

import numpy as np
import pytest
from tests.conftest import TRUTH

import rockid
from rockid import dynamics

D80 = "chi,chidot,chidot*|chi|"
CUBIC = rockid.RollModel("chi,chi^3,chidot,chidot*|chi|", [-26.6667, -20.0, 0.76485, -2.92173])


def _exact(rec, terms=D80):
    return rockid.identify(rec, "bt", terms=terms, order="exact")


def _noisy(rec, sigma, seed):
    return rec.copy(chi=rec.chi + np.random.default_rng(seed).normal(0, sigma, rec.n))


@pytest.mark.parametrize("x0, limit", [(0.1, 1e-4), (1.0, 5e-4)])
def test_noise_free_eq33_growth_and_decay(x0, limit):
    # issue 15: 0.01 % on growth from 0.1 rad, 0.05 % on decay from 1.0 rad (first
    # order: 0.05 % and 2.8 %)
    res = _exact(rockid.simulate("delta80", dt=0.01, x0=x0, t_end=30.0))
    assert res.trusted, res.warnings
    assert np.all(np.abs(res.coefficients / TRUTH - 1) < limit), res.coefficients
    assert res.diagnostics["order"] == "exact"
    assert res.diagnostics["self_check"]["passed"]
    assert res.bse is None  # noise-free: nothing to propagate, as order 1


@pytest.mark.parametrize("x0", [0.1, 1.0])
def test_noise_free_cubic_stiffness(x0):
    # first-order averaging is 2-9 % off here and says so (untrusted); the map is exact
    truth = np.array(CUBIC.coefficients)
    res = _exact(CUBIC.simulate(t_end=30.0, dt=0.01, x0=x0), ",".join(CUBIC.names))
    assert res.trusted, res.warnings
    assert np.all(np.abs(res.coefficients / truth - 1) < 5e-4), res.coefficients


def test_growth_and_decay_in_one_record():
    # a start above the cycle that decays onto it, and the cycle's other side: the
    # record holds both amplitudes' dynamics
    res = _exact(rockid.simulate("delta80", dt=0.01, x0=0.9, t_end=30.0))
    assert res.trusted
    assert np.all(np.abs(res.coefficients / TRUTH - 1) < 5e-4)


@pytest.mark.parametrize("name", ["vanderpol", "rayleigh", "nem21_5"])
def test_zoo_growth_noise_free(name):
    case = rockid.CASES[name]
    truth = np.array(case.model.coefficients)
    res = _exact(case.record("growth"), ",".join(case.model.names))
    assert res.trusted, res.warnings
    assert np.all(np.abs(res.coefficients / truth - 1) < 5e-4), res.coefficients


@pytest.mark.parametrize("name,kind,seed", [
    ("nem25", "growth", 8), ("nem25", "growth", 12), ("nem21_5", "growth", 7),
    ("nem21_5", "growth", 16), ("elzebda25_abs", "growth", 4), ("duffing", "decay", 13)])
def test_noisy_records_the_map_once_lost_converge(name, kind, seed):
    # the bt study's records (0.01 rad) on which the map did not converge, not even from
    # the true coefficients: NEM's records have 19 samples a half-cycle, and these noise
    # draws put a crossing 5-6 samples from an extremum, so every window is 5 samples
    # wide, where a quartic interpolated the noise; and one extremum read in each
    # NEM 21.5 record (a polynomial bent by the noise, its root beyond the window) was
    # 160 of its standard deviations off. Each fit now stays within a few of its own
    # standard errors of the truth
    from rockid.bench.grid import add_noise, record_rng, white

    case = rockid.CASES[name]
    truth = np.array(case.model.coefficients)
    clean = case.record(kind)
    rec = clean.copy(chi=add_noise(clean.chi, white(0.01),
                                   record_rng(f"{name} {kind}", "white 0.01", seed)))
    res = _exact(rec, ",".join(case.model.names))
    assert res.diagnostics["order"] == "exact"
    assert res.trusted, res.warnings
    z = (np.asarray(res.coefficients) - truth) / np.asarray(res.std_errors)
    assert np.all(np.abs(z) < 4), z


def test_missing_term_is_untrusted_with_the_reason():
    res = _exact(CUBIC.simulate(t_end=30.0, dt=0.01, x0=0.1))  # no chi^3 among the terms
    assert not res.trusted
    assert not res.diagnostics["self_check"]["passed"]
    assert any("misses the measured extrema and zero crossings" in w for w in res.warnings)


def test_standard_errors_match_the_monte_carlo_spread(delta80):
    fits, ses = [], []
    for seed in range(12):
        res = _exact(_noisy(delta80, 0.01, seed))
        assert res.trusted, res.warnings
        assert res.bse_kind is not None and "Gauss–Newton" in res.bse_kind
        fits.append(res.coefficients)
        ses.append(res.std_errors)
    fits = np.array(fits)
    rmse = np.sqrt(np.mean((fits - TRUTH) ** 2, axis=0))
    ratio = np.mean(ses, axis=0) / rmse
    # 12 seeds: the rms error is known to about +-20 %
    assert np.all((ratio > 0.65) & (ratio < 1.5)), ratio
    # and the spread is near the Cramér–Rao bound of this record (findings §5's table:
    # 0.0027, 0.41, 0.43 % at 0.01 rad), far below the first order's 6.9 / 2.3 / 2.4 x
    bound = rockid.uncertainty.crlb(rockid.CASES["delta80"].model, delta80.t, 0.01).values
    assert np.all(rmse / bound < 1.8), rmse / bound


def test_the_default_is_the_exact_map_and_order_one_is_kept(delta80):
    default = rockid.identify(delta80, "bt")
    exact = rockid.identify(delta80, "bt", order="exact")
    assert np.array_equal(default.coefficients, exact.coefficients)
    assert default.diagnostics["order"] == "exact"
    first = rockid.identify(delta80, "bt", order=1)
    assert "literal" in first.diagnostics and first.diagnostics["order"] == 1
    # first-order averaging's D1 bias on Eq. 33 (0.05 %), which the map removes
    assert abs(first.coefficients[0] / TRUTH[0] - 1) > 3e-4
    lit = rockid.identify(delta80, "bt", order=1, regressors="literal")
    assert abs(lit.coefficients[2]) < 0.1 * abs(TRUTH[2])  # the paper's literal fit, kept
    # a first-order setting alone still selects the paper's method (the old spelling)
    old = rockid.identify(delta80, "bt", regressors="literal")
    assert np.array_equal(old.coefficients, lit.coefficients)
    assert old.diagnostics["order"] == 1 and "exact_map_failure" not in old.diagnostics


def test_settings_of_the_first_order_method_are_refused(delta80):
    with pytest.raises(rockid.InputError, match="order"):
        rockid.identify(delta80, "bt", order=2)
    with pytest.raises(rockid.InputError, match="regressors"):
        rockid.identify(delta80, "bt", order="exact", regressors="literal")
    with pytest.raises(rockid.InputError, match="solver"):
        rockid.identify(delta80, "bt", order="exact", solver="dae")


def test_kernel_events_and_their_sensitivities():
    terms = rockid.parse_terms(D80)
    ev = dynamics.events(terms, TRUTH, 0.3, 0.0, (0.0, 20.0), max_count=40, sensitivities=True)
    assert ev.status == 2 and np.array_equal(ev.kind, np.arange(40) % 2 == 1)
    assert np.allclose(ev.x[ev.kind == 0], 0.0, atol=1e-12)
    ext = dynamics.extrema(terms, TRUTH, 0.3, 0.0, (0.0, 20.0))
    assert np.allclose(ev.t[ev.kind == 1], ext.t[:20], rtol=0, atol=1e-12)
    # the event's time sensitivity (-s_v / x'' at an extremum) against central differences
    F = dynamics.rhs(terms, TRUTH, ev.x, ev.v)
    dt = -ev.Sv[ev.kind == 1, 2] / F[ev.kind == 1]
    h = 1e-6
    up = dynamics.events(terms, TRUTH + [0, 0, h], 0.3, 0.0, (0.0, 20.0), max_count=40)
    dn = dynamics.events(terms, TRUTH - [0, 0, h], 0.3, 0.0, (0.0, 20.0), max_count=40)
    fd = (up.t - dn.t)[ev.kind == 1] / (2 * h)
    assert np.allclose(dt, fd, rtol=1e-5, atol=1e-8)


def test_trim_and_time_scale_invariance(delta80):
    base = _exact(delta80).coefficients
    shifted = _exact(delta80.copy(chi=delta80.chi - 0.24))
    assert shifted.trim == pytest.approx(-0.24, abs=1e-5)
    assert np.allclose(shifted.coefficients, base, rtol=1e-5)
    # the same motion in tau = k t: a term chi^p chidot^q scales by k^(q - 2)
    k = rockid.cases._TAU
    tau = _exact(rockid.CASES["delta80_tau"].record("default")).coefficients
    assert np.allclose(tau, base * np.array([k**-2, k**-1, k**-1]), rtol=1e-5)
