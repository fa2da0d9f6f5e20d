import math

import numpy as np
import pytest
from tests.conftest import TRUTH

import rockid
from rockid.errors import ConvergenceError, IdentifiabilityError, RecordError
from rockid.estimators.bt import BTEstimator, bt_equations


@pytest.mark.parametrize("dt", [0.005, 0.01, 0.02, 0.025])
def test_harmonic_bt_reproduces_eq33_within_0p2_percent(dt):
    rec = rockid.simulate("delta80", dt=dt)
    res = rockid.identify(rec, "bt")
    err = np.abs(res.coefficients / TRUTH - 1)
    assert np.all(err < 2e-3), err
    assert res.trim == 0.0  # symmetric record: no trim removed


def test_literal_regressors_fail_as_findings_say(delta80):
    res = rockid.identify(delta80, "bt")
    lit = res.diagnostics["literal"]["coefficients"]
    # the third harmonic of chidot|chi| is not in F: the literal fit shrinks D2 and D3
    assert abs(lit["chidot*|chi|"]) < 0.1 * abs(TRUTH[2])
    assert abs(lit["chidot"]) < 0.2 * TRUTH[1]
    assert res.diagnostics["literal"]["lse"] > 100 * res.diagnostics["harmonic"]["lse"]


def test_identified_model_has_the_averaged_limit_cycle(delta80):
    lco = rockid.identify(delta80, "bt").lco
    assert lco.amplitude == pytest.approx(3 * math.pi * TRUTH[1] / (4 * abs(TRUTH[2])), rel=1e-3)


def test_noise_0p01_twenty_seeds(delta80):
    fits = []
    for seed in range(20):
        noisy = delta80.copy(chi=delta80.chi + np.random.default_rng(seed).normal(0, 0.01,
                                                                                  delta80.n))
        fits.append(rockid.identify(noisy, "bt").coefficients)
    fits = np.array(fits)
    assert fits.shape == (20, 3)
    assert np.all(np.sign(fits) == np.sign(TRUTH))
    assert np.std(fits[:, 2], ddof=1) / abs(TRUTH[2]) < 0.015


def test_closed_form_solves_eqs_28_29():
    rng = np.random.default_rng(0)
    A = rng.uniform(0.1, 1.0, 50)
    Adot = rng.uniform(-0.3, 0.3, 50) * A
    wd2 = rng.uniform(20, 30, 50)
    mu = Adot / A
    C1, C2 = -wd2, 2 * mu
    omega = np.sqrt(wd2 - mu**2)
    r28, r29 = bt_equations(mu, omega, A, A, Adot, C1, C2)
    assert np.max(np.abs(r28)) < 1e-12 and np.max(np.abs(r29)) < 1e-12
    r28, r29 = bt_equations(mu, omega, 1.01 * A, A, Adot, C1, C2)  # off the solution
    assert np.min(np.abs(r29)) > 1e-3


def test_dae_with_step5_Cs_lands_on_closed_form(delta80_decay):
    closed = BTEstimator().fit(delta80_decay).result_
    dae = BTEstimator(solver="dae").fit(delta80_decay).result_
    assert dae.diagnostics["solver"] == "dae"
    assert dae.diagnostics["dae_drift_a_over_A"] < 1e-4
    assert np.allclose(dae.coefficients, closed.coefficients, rtol=1e-3)


def test_dae_with_constant_Cs_satisfies_eqs_28_29(delta80_decay):
    est = BTEstimator(C1=-26.0, C2=-0.2, rtol=1e-8, atol=1e-10)
    tr = est.trial(delta80_decay)
    assert tr["diagnostics"]["solver"] == "dae"
    t, a, theta = tr["t"], tr["a"], tr["theta"]
    # y' of the integrated solution, by differences, must satisfy G(y', y, t) = 0
    mu_fd = np.gradient(a, t, edge_order=2) / a
    om_fd = np.gradient(theta, t, edge_order=2)
    r28, r29 = bt_equations(mu_fd, om_fd, a, tr["A"], tr["Adot"], tr["C1"], tr["C2"])
    scale = np.max(np.abs(tr["omega"])) ** 3  # size of the terms in Eqs. (28)-(29)
    inner = slice(5, -5)
    assert np.max(np.abs(r28[inner])) < 1e-5 * scale
    assert np.max(np.abs(r29[inner])) < 1e-5 * scale
    # and the solution is really a different one from the closed form
    assert tr["diagnostics"]["dae_drift_a_over_A"] > 1e-3


def test_dae_refuses_a_growing_record(delta80):
    with pytest.raises(ConvergenceError, match="unstable"):
        BTEstimator(solver="dae").fit(delta80)


def test_dae_refuses_the_limit_cycle():
    rec = rockid.simulate("delta80", x0=1.0, t_end=30.0)
    with pytest.raises(ConvergenceError, match="singular|unstable"):
        BTEstimator(solver="dae").fit(rec)


def test_even_terms_are_refused(delta80):
    with pytest.raises(IdentifiabilityError, match="chi\\^2.*no first harmonic"):
        rockid.identify(delta80, "bt", terms="chi,chidot,chidot*|chi|,chi^2")


def test_input_terms_are_refused(delta80):
    with pytest.raises(IdentifiabilityError, match="free oscillations"):
        rockid.identify(delta80, "bt", terms="chi,chidot,u")


def test_trim_is_estimated_and_removed(delta80):
    shifted = delta80.copy(chi=delta80.chi - 0.24)
    res = rockid.identify(shifted, "bt")
    assert res.trim == pytest.approx(-0.24, abs=1e-5)
    assert np.allclose(res.coefficients, rockid.identify(delta80, "bt").coefficients, rtol=1e-4)


def test_no_oscillation_and_too_short(delta80):
    t = np.arange(0, 10, 0.01)
    with pytest.raises(RecordError, match="does not oscillate"):
        rockid.identify(rockid.RollRecord(t, 0.3 * np.exp(-t)), "bt")
    noise = np.random.default_rng(0).normal(0, 0.01, t.size)
    with pytest.raises(RecordError, match="does not oscillate"):
        rockid.identify(rockid.RollRecord(t, noise), "bt")
    with pytest.raises(RecordError, match="at least 3"):
        rockid.identify(delta80.window(0, 1.8), "bt")


def test_estimator_contract():
    est = BTEstimator(regressors="literal")
    params = est.get_params()
    assert params["regressors"] == "literal" and "terms" in params
    est.set_params(regressors="harmonic")
    assert est.regressors == "harmonic"
    with pytest.raises(rockid.InputError, match="no setting"):
        est.set_params(bogus=1)
    assert not hasattr(est, "result_")


def test_result_reads_like_statsmodels(delta80):
    res = rockid.identify(delta80, "bt")
    assert list(res.params.index) == ["chi", "chidot", "chidot*|chi|"]
    assert res.bse is None
    with pytest.raises(rockid.InputError, match="no standard errors"):
        res.conf_int()
    text = res.summary()
    assert "chidot*|chi|" in text and "bt" in text
    d = res.to_dict()
    assert set(d) >= {"method", "terms", "coefficients", "std_errors", "trim", "lco",
                      "runtime_s", "diagnostics"}
