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
