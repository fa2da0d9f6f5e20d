"""The one dynamics kernel against independent truth.

References: scipy's DOP853 at rtol 1e-12 on a plain right-hand side written
here (not the kernel's), closed forms of the linear oscillator, and central
finite differences of the kernel's own simulation for the sensitivities and
the Jacobian.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rockid
from rockid import RollModel, dynamics
from rockid.terms import parse_terms

EQ33 = ("chi,chidot,chidot*|chi|", [-26.6667, 0.76485, -2.92173])
DUFFING = ("chi,chidot,chi^3", [-16.0, -0.4, -30.0])
QUADRATIC = ("chi,chidot,chidot*|chidot|,chi^2,1", [-20.0, 0.3, -0.8, 4.0, 0.5])
FORCED = ("chi,chidot,chi^3,chidot*|chi|,u", [-16.0, -0.4, -30.0, 0.2, 5.0])


def _reference(terms, coef, t, x0, v0, u=None):
    """x(t) by scipy DOP853 on a right-hand side evaluated term by term in plain floats."""
    expo = [(tm.p, tm.q, tm.r, tm.s, tm.m) for tm in parse_terms(terms)]

    def rhs(tt, y):
        x, v = y
        uu = 0.0 if u is None else float(np.interp(tt, t, u))  # first-order hold
        f = 0.0
        for c, (p, q, r, s, m) in zip(coef, expo):
            f += c * x**p * v**q * abs(x) ** r * abs(v) ** s * (uu if m else 1.0)
        return [v, f]

    sol = solve_ivp(rhs, (t[0], t[-1]), [x0, v0], method="DOP853", t_eval=t, rtol=1e-12,
                    atol=1e-14)
    assert sol.success
    return sol.y


def _input(t):
    rng = np.random.default_rng(0)
    freqs = np.array([0.7, 1.9, 3.4, 6.3])
    phase = rng.uniform(0, 2 * np.pi, freqs.size)
    return np.sum(np.cos(freqs[:, None] * t + phase[:, None]), axis=0) / 2


def test_eq33_60s_matches_dop853_reference_to_1e8():
    t = np.arange(6001) * 0.01
    rec = rockid.get_case("delta80").model.simulate(t_end=60.0, dt=0.01, x0=0.1)
    x_ref, v_ref = _reference(*EQ33, t, 0.1, 0.0)
    assert np.max(np.abs(rec.chi - x_ref)) < 1e-8
    assert np.max(np.abs(rec.metadata["chidot_true"] - v_ref)) < 1e-7
    # the record grows into the limit cycle: the comparison covers the kinks at full swing
    assert np.ptp(rec.chi[-600:]) > 1.0


@pytest.mark.parametrize("spec,x0,v0", [(DUFFING, 0.8, 0.0), (QUADRATIC, 0.3, -1.0),
                                        (EQ33, 1.0, 0.5)], ids=["duffing", "quadratic", "eq33"])
def test_free_models_match_reference(spec, x0, v0):
    t = np.arange(0, 20.0, 0.02)
    traj = dynamics.simulate(parse_terms(spec[0]), spec[1], t, x0, v0)
    x_ref, v_ref = _reference(*spec, t, x0, v0)
    assert not traj.diverged
    assert np.max(np.abs(traj.x - x_ref)) < 1e-8
    assert np.max(np.abs(traj.v - v_ref)) < 1e-7


@pytest.mark.parametrize("spec,x0,v0,dt", [(DUFFING, 0.8, 0.0, 0.01), (QUADRATIC, 0.3, -1.0, 0.002),
                                           (EQ33, 1.0, 0.5, 0.01), (EQ33, 0.1, 0.0, 0.05)],
                         ids=["duffing", "quadratic", "eq33", "eq33-coarse"])
def test_dense_output_run_matches_reference(spec, x0, v0, dt):
    # steps of theta / rho spanning several samples (kinks of |x| and |x'| included),
    # read off DOP853's dense output: at the exact map's theta, ~1e-8 of the amplitude
    t = np.arange(0, 20.0, dt)
    x_ref, v_ref = _reference(*spec, t, x0, v0)
    for theta, tol in ((0.35, 1e-7), (0.15, 1e-9)):
        traj = dynamics.simulate(parse_terms(spec[0]), spec[1], t, x0, v0, dense=True,
                                 theta=theta)
        assert not traj.diverged and traj.S is None
        assert np.max(np.abs(traj.x - x_ref)) < tol * np.max(np.abs(x_ref))
        assert np.max(np.abs(traj.v - v_ref)) < tol * np.max(np.abs(v_ref))


def test_dense_output_refuses_inputs_and_sensitivities():
    t = np.arange(0, 1.0, 0.01)
    with pytest.raises(ValueError, match="free run"):
        dynamics.simulate(parse_terms(EQ33[0]), EQ33[1], t, 0.1, 0.0, dense=True,
                          sensitivities=True)
    with pytest.raises(ValueError, match="free run"):
        dynamics.simulate(parse_terms(FORCED[0]), FORCED[1], t, 0.1, 0.0, u=np.zeros(t.size),
                          dense=True)


def test_forced_model_with_trim_matches_reference():
    t = np.arange(0, 30.0, 0.01)
    u = _input(t)
    model = RollModel(FORCED[0], FORCED[1], trim=-0.15)
    rec = model.simulate(t=t, u=u, x0=0.05, v0=0.0)
    x_ref, _ = _reference(*FORCED, t, 0.05, 0.0, u)
    assert np.max(np.abs(rec.chi - (x_ref - 0.15))) < 1e-8


def test_linear_oscillator_extrema_closed_form():
    d1, d2 = -25.0, 0.3  # growing: x = e^{mu t} cos(w t), v0 = mu
    mu, w = d2 / 2, math.sqrt(-d1 - (d2 / 2) ** 2)
    run = dynamics.extrema(parse_terms("chi,chidot"), [d1, d2], 1.0, mu, (0.0, 10.0))
    k = np.arange(run.t.size)
    t_exact = (np.arctan(mu / w) + k * math.pi) / w  # v = 0 where tan(w t) = mu / w
    assert run.status == 0 and run.t.size == int((10.0 * w - np.arctan(mu / w)) / math.pi) + 1
    assert np.max(np.abs(run.t - t_exact)) < 1e-10
    assert np.max(np.abs(run.x - np.exp(mu * t_exact) * np.cos(w * t_exact))) < 1e-10


def test_extrema_of_a_kinked_model_match_reference_events():
    terms, coef = parse_terms("chi,chidot,chidot*|chidot|,chidot*|chi|"), [-20.0, 0.5, -0.05, -1.0]
    run = dynamics.extrema(terms, coef, 0.1, 0.0, (0.0, 15.0))

    def rhs(t, y):
        x, v = y
        return [v, -20.0 * x + 0.5 * v - 0.05 * v * abs(v) - 1.0 * v * abs(x)]

    def turn(t, y):
        return y[1]

    sol = solve_ivp(rhs, (0, 15.0), [0.1, 0.0], method="DOP853", rtol=1e-12, atol=1e-14,
                    events=turn)
    te, xe = sol.t_events[0], sol.y_events[0][:, 0]
    te, xe = te[te > 1e-9], xe[te > 1e-9]  # scipy reports the start at rest as an event
    assert run.t.size == te.size
    assert np.max(np.abs(run.t - te)) < 1e-8 and np.max(np.abs(run.x - xe)) < 1e-9


def test_divergence_is_reported_not_raised():
    traj = dynamics.simulate(parse_terms("chi,chidot"), [25.0, 0.0], np.arange(0, 10, 0.01),
                             1.0, 0.0)
    assert traj.diverged and np.isnan(traj.x[-1]) and np.isfinite(traj.x[0])
    with pytest.raises(rockid.InputError, match="diverge"):
        RollModel("chi,chidot", [25.0, 0.0]).simulate(t_end=10.0)


def test_result_does_not_depend_on_the_sampling_step():
    model = rockid.get_case("delta80").model
    fine = model.simulate(t_end=30.0, dt=0.001, x0=0.1)
    coarse = model.simulate(t_end=30.0, dt=0.05, x0=0.1)
    common = fine.chi[::50]
    assert common.size == coarse.chi.size
    assert np.max(np.abs(common - coarse.chi)) < 1e-9
    # and a non-uniform grid lands on the same trajectory
    t = np.sort(np.concatenate(([0.0, 30.0], np.random.default_rng(1).uniform(0, 30, 700))))
    odd = model.simulate(t=t, x0=0.1)
    assert np.max(np.abs(odd.chi - np.interp(t, fine.t, fine.chi))) < 1e-5  # interp error
    ref = _reference(*EQ33, t, 0.1, 0.0)[0]
    assert np.max(np.abs(odd.chi - ref)) < 1e-8


@pytest.mark.parametrize("spec,x0,v0,forced", [(EQ33, 0.1, 0.0, False),
                                               (QUADRATIC, 0.3, -1.0, False),
                                               (FORCED, 0.05, 0.2, True)],
                         ids=["eq33", "quadratic", "forced"])
def test_sensitivities_match_central_differences(spec, x0, v0, forced):
    terms, coef = parse_terms(spec[0]), np.array(spec[1], dtype=float)
    t = np.arange(0, 15.0, 0.01)
    u = _input(t) if forced else None
    traj = dynamics.simulate(terms, coef, t, x0, v0, u, sensitivities=True)
    theta = np.concatenate((coef, [x0, v0]))
    nt = coef.size
    for j in range(theta.size):
        step = 1e-5 * max(abs(theta[j]), 0.1)
        up, dn = theta.copy(), theta.copy()
        up[j] += step
        dn[j] -= step
        xu = dynamics.simulate(terms, up[:nt], t, up[nt], up[nt + 1], u).x
        xd = dynamics.simulate(terms, dn[:nt], t, dn[nt], dn[nt + 1], u).x
        fd = (xu - xd) / (2 * step)
        scale = np.max(np.abs(fd))
        assert scale > 0
        assert np.max(np.abs(traj.S[:, j] - fd)) < 1e-6 * scale, terms[j].name if j < nt else j


def test_crlb_sensitivities_wrapper_keeps_its_contract(delta80):
    from rockid.uncertainty import sensitivities

    model = rockid.get_case("delta80").model
    chi, S = sensitivities(model, delta80.t, 0.1, 0.0)
    assert S.shape == (delta80.n, 5)
    assert np.max(np.abs(chi - delta80.chi)) < 1e-12  # the same kernel as simulate
    assert np.allclose(S[0], [0, 0, 0, 1, 0])


@pytest.mark.parametrize("spec", [EQ33, QUADRATIC, FORCED], ids=["eq33", "quadratic", "forced"])
def test_rhs_and_jacobian_match_terms_and_finite_differences(spec):
    terms, coef = parse_terms(spec[0]), np.array(spec[1], dtype=float)
    rng = np.random.default_rng(2)
    x, v, u = rng.normal(0, 0.5, 50), rng.normal(0, 2.0, 50), rng.normal(0, 1.0, 50)
    model = RollModel(terms, coef)
    f = dynamics.rhs(terms, coef, x, v, u)
    assert np.allclose(f, model.moment(x, v, u), rtol=1e-14, atol=1e-14)
    jac = dynamics.jacobian(terms, coef, x, v, u)
    h = 1e-6
    fx = (dynamics.rhs(terms, coef, x + h, v, u) - dynamics.rhs(terms, coef, x - h, v, u)) / (2 * h)
    fv = (dynamics.rhs(terms, coef, x, v + h, u) - dynamics.rhs(terms, coef, x, v - h, u)) / (2 * h)
    assert np.allclose(jac[:, 1, 0], fx, rtol=1e-7, atol=1e-7)
    assert np.allclose(jac[:, 1, 1], fv, rtol=1e-7, atol=1e-7)
    assert np.all(jac[:, 0, 0] == 0) and np.all(jac[:, 0, 1] == 1)
    # and the kernel's partials are the term library's (one definition of the model)
    dx = sum(c * tm.partials(x, v, u)[0] for c, tm in zip(coef, terms))
    assert np.allclose(jac[:, 1, 0], dx, rtol=1e-13, atol=1e-13)


def test_written_out_stages_are_scipys_dop853_tableau():
    from scipy.integrate._ivp import dop853_coefficients as ref

    from rockid.dynamics import _A, _B, _C, _rk

    assert np.array_equal(_A, ref.A[:12, :12]) and np.array_equal(_B, ref.B)
    # the dense output's extra stages and interpolant (dynamics.simulate(dense=True))
    from rockid._kernel import _A_EXTRA, _C_EXTRA, _D_DENSE

    assert np.array_equal(_A_EXTRA, ref.A[12:16, :16])
    assert np.array_equal(_C_EXTRA, ref.C[12:16]) and np.array_equal(_D_DENSE, ref.D)
    assert np.array_equal(_C, ref.C[:12])
    # one step of the kernel's literal-coded stages = the tableau applied by hand
    terms, coef = parse_terms(DUFFING[0]), np.array(DUFFING[1])
    E = dynamics.exponents(terms)

    def f(z):
        x, v = z
        return np.array([v, coef[0] * x + coef[1] * v + coef[2] * x**3])

    z0, h = np.array([0.7, -1.3]), 0.05
    K = np.zeros((12, 2))
    for i in range(12):
        K[i] = f(z0 + h * (_A[i, :i] @ K[:i]))
    by_hand = z0 + h * (_B @ K)
    out = np.empty(2)
    _rk(z0, h, 0.0, 0.0, coef, E, 0, 0.0, 0.0, np.empty((12, 2)), np.empty(3),
        np.empty((4, 4)), np.empty(2), out)
    assert np.allclose(out, by_hand, rtol=1e-14, atol=1e-15)
