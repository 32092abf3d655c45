"""The laws of docs/method.md ("The proposed law", "The baselines"): identities, signs, symmetry, domain guards,
PID terms, safety halt."""

import numpy as np
import pytest

from ppc_gym.control import PID, ProposedPPC, TwoFunnelPPC, alpha, controller_class, ppc_law
from ppc_gym.control.base import RATIO_MAX

W1 = np.array([0.05, 0.05, 0.075])
W2 = np.array([3.0, 3.5, 3.5])
A = np.array([15.0, 15.0, 10.0])
C = np.array([35.0, 35.0, 15.0])


def ppc(t_u=1.0):
    return ProposedPPC(W1, W2, A, C, t_u=t_u)


def test_alpha_is_zero_at_start_and_one_after_t_u():
    assert alpha(0.0, 2.0) == 0.0
    assert np.all(alpha([2.0, 2.5, 100.0], 2.0) == 1.0)
    ts = np.linspace(0, 2, 201)
    assert np.all(np.diff(alpha(ts, 2.0)) > 0)
    assert ppc(2.0).alpha(1.0) == pytest.approx(0.5)


def test_torque_is_zero_at_t0_whatever_the_state():
    law = ppc()
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, dq, qd = rng.normal(size=(3, 3)) * 0.02
        tau = law(0.0, q, dq, qd, np.zeros(3))
        assert np.all(tau == 0.0)
        assert np.all(law.lambda1 == 0.0) and np.all(law.lambda2 == 0.0)


def test_law_matches_the_written_equations():
    law = ppc(t_u=1.0)
    t, q, dq, qd = 0.3, np.array([0.01, -0.02, 0.03]), np.array([0.1, 0.2, -0.3]), np.zeros(3)
    al = 0.5 - 0.5 * np.cos(np.pi * t / 1.0)
    lam1 = al * (q - qd)
    chi = np.tan(np.pi * lam1 / (2 * W1))
    lam2 = al * dq + A * chi
    beta = 1 / (W2 * np.cos(np.pi * lam2 / (2 * W2)) ** 2)
    delta = np.tan(np.pi * lam2 / (2 * W2))
    np.testing.assert_allclose(law(t, q, dq, qd, np.zeros(3)), -C * beta * delta, rtol=1e-12)
    np.testing.assert_allclose(law.lambda2, lam2, rtol=1e-12)


def test_fast_per_joint_law_equals_the_vectorised_statement():
    law = ppc(t_u=0.4)
    rng = np.random.default_rng(2)
    for t in (0.0, 0.1, 0.3, 1.0):
        for scale in (0.001, 0.02, 0.2):  # inside, near and far outside the domain
            q, dq, qd = rng.normal(0, scale, 3), rng.normal(0, 10 * scale, 3), rng.normal(0, scale, 3)
            tau, lam1, lam2, flags = ppc_law(t, q, dq, qd, W1, W2, A, C, 0.4)
            np.testing.assert_allclose(law(t, q, dq, qd, np.zeros(3)), tau, rtol=1e-12)
            np.testing.assert_allclose(law.lambda1, lam1, rtol=1e-12)
            np.testing.assert_allclose(law.lambda2, lam2, rtol=1e-12)
            assert law.domain_violation.tolist() == flags.tolist()


def test_torque_opposes_the_error_at_rest():
    law = ppc()
    for e in (1e-3, 0.01, 0.04):
        tau = law(2.0, np.full(3, e), np.zeros(3), np.zeros(3), np.zeros(3))
        assert np.all(tau < 0)
        tau = law(2.0, np.full(3, -e), np.zeros(3), np.zeros(3), np.zeros(3))
        assert np.all(tau > 0)


def test_law_is_odd_in_the_error_and_velocity():
    law = ppc()
    rng = np.random.default_rng(1)
    e, dq = rng.uniform(-0.004, 0.004, 3), rng.uniform(-0.1, 0.1, 3)
    plus = law(1.5, e, dq, np.zeros(3), np.zeros(3))
    minus = law(1.5, -e, -dq, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(plus, -minus, rtol=1e-12)


@pytest.mark.parametrize("e", [0.05, 0.2, 5.0, -1e6])
def test_domain_guard_never_returns_nan_and_flags(e):
    law = ppc()
    tau = law(2.0, np.array([e, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    assert np.all(np.isfinite(tau))
    assert law.domain_violation[0] and not law.domain_violation[1:].any()
    assert np.sign(tau[0]) == -np.sign(e)  # still pushes back toward the reference


def test_lambda2_guard_flags_velocity_out_of_bound():
    law = ppc()
    law(2.0, np.zeros(3), np.array([10.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert law.domain_violation.tolist() == [True, False, False]
    law(2.0, np.zeros(3), np.array([0.9 * 3.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert not law.domain_violation.any()


def test_bad_parameters_are_refused_with_their_name():
    with pytest.raises(ValueError, match="w2"):
        ProposedPPC(W1, [3.0, -1.0, 3.0], A, C)
    with pytest.raises(ValueError, match="a must have|a must be"):
        ProposedPPC(W1, W2, [1.0, 2.0], C)
    with pytest.raises(ValueError, match="t_u"):
        ProposedPPC(W1, W2, A, C, t_u=0.0)
    with pytest.raises(ValueError, match="unknown controller"):
        controller_class("lqr")


def test_pid_terms_and_sign():
    pid = PID(P=[2.0], I=[10.0], D=[0.5], dt=0.01)
    tau = pid(0.0, np.array([0.0]), np.array([0.0]), np.array([0.1]), np.array([0.2]))
    # e_c = q_d - q = 0.1; integral = 0.1 * 0.01; de_c = 0.2
    assert tau[0] == pytest.approx(2.0 * 0.1 + 10.0 * 0.001 + 0.5 * 0.2)
    for _ in range(9):
        tau = pid(0.0, np.array([0.0]), np.array([0.2]), np.array([0.1]), np.array([0.2]))
    assert pid.integral[0] == pytest.approx(0.01)
    assert tau[0] == pytest.approx(2.0 * 0.1 + 10.0 * 0.01)
    pid.reset()
    assert pid.integral[0] == 0.0


def test_pid_anti_windup_clamps_the_integral_term():
    pid = PID(P=[0.0], I=[10.0], D=[0.0], dt=0.01, anti_windup=True, tau_limit=[5.0])
    for _ in range(1000):
        tau = pid(0.0, np.array([0.0]), np.array([0.0]), np.array([1.0]), np.array([0.0]))
    assert tau[0] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="tau_limit"):
        PID(P=[1.0], I=[1.0], D=[1.0], anti_windup=True)


def funnel(**kw):
    return TwoFunnelPPC(K_q=[0.5], K_y=[0.4], rho_q=[0.024], rho_y=[0.3], **kw)


def test_funnel_matches_the_written_equations_and_sign():
    law = funnel()
    e, dq, dqd = 0.002, 0.05, 0.02
    xi_q = e / 0.024
    dq_r = dqd - 0.5 * np.log((1 + xi_q) / (1 - xi_q))
    xi_y = (dq - dq_r) / 0.3
    expected = -0.4 * np.log((1 + xi_y) / (1 - xi_y))
    tau = law(0.0, np.array([e]), np.array([dq]), np.array([0.0]), np.array([dqd]))
    assert tau[0] == pytest.approx(expected)
    assert tau[0] < 0  # a positive error is pushed back


def test_funnel_scaled_variant_multiplies_by_two_over_one_minus_xi_squared():
    plain, scaled = funnel(), funnel(scaled=True)
    args = (0.0, np.array([0.0]), np.array([0.06]), np.array([0.0]), np.array([0.0]))
    xi_y = 0.06 / 0.3
    assert scaled(*args)[0] == pytest.approx(plain(*args)[0] * 2 / (1 - xi_y**2))


def test_funnel_shrinking_rho():
    law = funnel(rho_q_inf=[0.01], l_q=[2.0])
    assert law.rho_q(0.0)[0] == pytest.approx(0.024)
    assert law.rho_q(1.0)[0] == pytest.approx(0.014 * np.exp(-2.0) + 0.01)


def test_funnel_guard_and_safety_halt():
    law = funnel(halt_limit=0.9)
    tau = law(0.0, np.array([0.5]), np.array([0.0]), np.array([0.0]), np.array([0.0]))
    assert np.isfinite(tau).all() and law.domain_violation[0] and not law.halted
    law(0.0, np.array([0.95]), np.array([0.0]), np.array([0.0]), np.array([0.0]))
    assert law.halted
    law.reset()
    assert not law.halted and not law.domain_violation.any()


def test_ratio_max_keeps_tan_finite():
    assert np.isfinite(np.tan(np.pi / 2 * RATIO_MAX))


def test_t_u_has_one_default():
    """ProposedPPC without t_u ramps alpha over DEFAULT_T_U, the value the shipped gain sets and the env use."""
    from ppc_gym.control.law import DEFAULT_T_U

    law = ProposedPPC(W1, W2, A, C)
    assert law.t_u == DEFAULT_T_U == 0.1
    assert law.alpha(0.05) == pytest.approx(0.5) and law.alpha(0.1) == 1.0
