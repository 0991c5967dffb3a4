import numpy as np
import pytest

from softhand_sim.hand.synergy import AdaptiveSynergy, SynergyError

# the 2016 SoftHand transmission: thumb_abd 1.3, index -0.2, middle 0.001, ring 0.2, little 0.4, 14 flexions
R_2016 = [1.3, -0.2, 0.001, 0.2, 0.4] + [1.0] * 14


def test_2016_free_closure_is_0439_per_flexion_joint():
    syn = AdaptiveSynergy(R_2016, np.ones(19), sigma_scaling=7.0, effort_scaling=-1.0)
    rer = float(np.asarray(R_2016) @ np.asarray(R_2016))
    assert rer == pytest.approx(15.93, abs=0.005)
    q = syn.free_closure(1.0)
    assert q[5:] == pytest.approx(np.full(14, 0.439), abs=5e-4)
    assert q[0] == pytest.approx(1.3 * 7.0 / rer)
    assert syn.free_closure(0.5) == pytest.approx(0.5 * q)


def test_exact_equilibrium_with_unit_effort_scaling():
    rng = np.random.default_rng(3)
    E = rng.uniform(0.5, 2.0, 6)
    R = rng.uniform(-0.5, 1.5, (2, 6))
    q_rest = rng.uniform(-0.2, 0.2, 6)
    syn = AdaptiveSynergy(R, E, q_rest, sigma_scaling=[2.0, 3.0], sigma_offset=[0.1, 0.0],
                          effort_scaling=-1.0)
    sigma = np.array([0.7, 0.3])
    tau_c = rng.normal(0.0, 0.3, 6)
    f = syn.tendon_force(sigma, tau_c)
    q = syn.equilibrium(sigma, tau_c)
    # eq. 8 balances the contact torques, and the tendon length constraint (eq. 2) holds
    assert np.abs(syn.residual(q, f, tau_c)).max() < 1e-12
    assert R @ (q - q_rest) == pytest.approx(np.array([2.0, 3.0]) * (sigma + [0.1, 0.0]), abs=1e-12)


def test_contact_raises_tendon_force_when_a_finger_is_blocked():
    syn = AdaptiveSynergy(R_2016, np.ones(19), sigma_scaling=7.0, effort_scaling=-1.0)
    tau_c = np.zeros(19)
    tau_c[6] = -0.3          # a contact pushing an index flexion joint open
    assert syn.tendon_force(1.0, tau_c)[0] > syn.tendon_force(1.0)[0]


def test_configuration_dependent_R_hook():
    def R_of_q(q):
        return np.array([[1.0 + 0.5 * q[0], 1.0]])
    syn = AdaptiveSynergy([1.0, 1.0], [1.0, 1.0], sigma_scaling=1.0, R_of_q=R_of_q)
    assert syn.R() == pytest.approx(np.array([[1.0, 1.0]]))
    assert syn.R([0.4, 0.0]) == pytest.approx(np.array([[1.2, 1.0]]))
    assert not np.allclose(syn.matrices([0.4, 0.0]).D, syn.matrices().D)
    tau = syn.joint_torques([2.0], [0.4, 0.1])
    assert tau == pytest.approx([1.2 * 2.0 - 0.4, 2.0 - 0.1])


@pytest.mark.parametrize('kwargs, match', [
    ({'R': [1.0, 1.0], 'E': [1.0, -1.0]}, 'positive definite'),
    ({'R': [1.0, 1.0], 'E': [1.0, 1.0, 1.0]}, 'E must be'),
    ({'R': [0.0, 0.0], 'E': [1.0, 1.0]}, 'singular'),
    ({'R': [1.0, np.nan], 'E': [1.0, 1.0]}, 'finite'),
    ({'R': [1.0, 1.0], 'E': [1.0, 1.0], 'q_rest': [0.0]}, 'q_rest'),
])
def test_bad_parameters_raise_clear_errors(kwargs, match):
    with pytest.raises(SynergyError, match=match):
        AdaptiveSynergy(**kwargs)


def _random_synergy(rng, n_a, n_u, **kw):
    R = rng.uniform(-0.5, 1.5, (n_a, n_u))
    E = rng.uniform(0.3, 3.0, n_u)
    q_rest = rng.uniform(-0.2, 0.2, n_u)
    return AdaptiveSynergy(R, E, q_rest, sigma_scaling=rng.uniform(1.0, 4.0, n_a),
                           sigma_offset=rng.uniform(-0.1, 0.1, n_a), effort_scaling=rng.uniform(-1.0, -0.3),
                           **kw)


@pytest.mark.parametrize('n_a', [1, 2, 3])
def test_substep_law_is_the_reference_law_over_random_states(n_a):
    """SubstepLaw (plain lists, the emulator's law) against AdaptiveSynergy (numpy): eq. 4 with the tendon
    clamp, eqs. 3/8 inside the joint limits, the clamped spring target and the soft limit springs beyond
    them (E (clip(q_rest + E^-1 R^T f) - q) - k_lim * excess)."""
    rng = np.random.default_rng(11 + n_a)
    n_u, margin, k_lim = 7, 0.01, 1.5
    checked = {'free': 0, 'clamped': 0, 'beyond': 0}
    for _ in range(40):
        syn = _random_synergy(rng, n_a, n_u)
        lower, upper = rng.uniform(-1.5, -0.3, n_u), rng.uniform(0.3, 1.5, n_u)
        f_max = rng.uniform(0.5, 5.0, n_a)
        law = syn.substep_law(f_max, lower, upper, margin, k_lim)
        for _ in range(10):
            sigma = rng.uniform(0.0, 1.0, n_a)
            tau_c = rng.normal(0.0, 0.5, n_u)
            q_u = rng.uniform(-1.7, 1.7, n_u)
            f = np.array(law.tendon_force(law.s(sigma.tolist()), law.contact_term(tau_c.tolist())))
            f_ref = np.clip(syn.tendon_force(sigma, tau_c), 0.0, f_max)
            np.testing.assert_allclose(f, f_ref, rtol=1e-12, atol=1e-12)
            tau = np.array(law.joint_torques(f.tolist(), q_u.tolist()))
            lo, hi = np.minimum(lower + margin, syn.q_rest), np.maximum(upper - margin, syn.q_rest)
            E = np.diag(syn.E)
            target = syn.q_rest + syn.R().T @ f / E
            ref = E * (np.clip(target, lo, hi) - q_u) - k_lim * (np.maximum(q_u - hi, 0.0)
                                                                - np.maximum(lo - q_u, 0.0))
            np.testing.assert_allclose(tau, ref, rtol=1e-12, atol=1e-12)
            free = (target > lo) & (target < hi) & (q_u > lo) & (q_u < hi)
            np.testing.assert_allclose(tau[free], syn.joint_torques(f, q_u)[free], rtol=1e-12, atol=1e-12)
            checked['free'] += int(free.sum())
            checked['clamped'] += int(((target <= lo) | (target >= hi)).sum())
            checked['beyond'] += int(((q_u < lo) | (q_u > hi)).sum())
    assert min(checked.values()) >= 50, checked


def test_substep_law_follows_a_configuration_dependent_R():
    """at(q_u) re-evaluates A, B and R^T: the law then matches the reference at that q_u."""
    rng = np.random.default_rng(5)
    base = rng.uniform(0.5, 1.5, (2, 5))

    def R_of_q(q):
        return base * (1.0 + 0.3 * np.tanh(q[0]))
    syn = _random_synergy(rng, 2, 5, R_of_q=R_of_q)
    law = syn.substep_law()                        # no cap, no limits
    for _ in range(20):
        q_u, sigma, tau_c = rng.uniform(-1, 1, 5), rng.uniform(0, 1, 2), rng.normal(0.0, 0.2, 5)
        law.at(q_u.tolist())
        f_ref = syn.tendon_force(sigma, tau_c, q_u=q_u)
        f = law.tendon_force(law.s(sigma.tolist()), law.contact_term(tau_c.tolist()))
        np.testing.assert_allclose(f, np.maximum(f_ref, 0.0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(law.joint_torques(f, q_u.tolist()), syn.joint_torques(f, q_u),
                                   rtol=1e-12, atol=1e-12)


def test_substep_law_checks_its_parameters():
    syn = AdaptiveSynergy([1.0, 1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match='limit_margin'):
        syn.substep_law(limit_margin=-0.1)
    coupled = AdaptiveSynergy([1.0, 1.0], [[1.0, 0.2], [0.2, 1.0]])
    with pytest.raises(SynergyError, match='diagonal'):
        coupled.substep_law()
