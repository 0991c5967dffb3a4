import math

import numpy as np
import pybullet as pb
import pytest

from softhand_sim.emulator.hand_emulator import HandEmulator, SimulationExploded
from softhand_sim.engine import physics
from softhand_sim.hand import softhand, write_urdf
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose

TILTED = Pose((0.0, 0.0, 0.6), pb.getQuaternionFromEuler([0.4, -1.1, 0.3]))


@pytest.fixture
def client():
    cid = physics.make_client()
    yield cid
    physics.disconnect(cid)


def run(em, seconds):
    for _ in range(int(round(seconds / em.control_dt))):
        em.control_step()


def u_state(em):
    q, dq = em.underactuated_state()
    return q, dq


def test_timing_attributes(client):
    em = HandEmulator(client, load_hand_model('softhand'), TILTED)
    assert (em.physics_dt, em.substeps, em.control_dt) == (0.001, 10, pytest.approx(0.01))
    t0 = em.time
    em.control_step()
    assert em.time - t0 == pytest.approx(0.01)
    assert em.step_timing['steps'] == 10


@pytest.mark.parametrize('name', ['softhand', 'threefinger'])
def test_free_closure_matches_q_rest_plus_D_sigma(client, name):
    """At rest without contact q = q_rest + D sigma (clamped to limits) within 0.02 rad, with the palm
    tilted (gravity compensation on); the second hand needs no emulator change."""
    m = load_hand_model(name)
    em = HandEmulator(client, m, TILTED)
    for sigma in (0.25, 0.5, 1.0):
        em.command_synergy(sigma)
        run(em, 1.2)
        q, dq = u_state(em)
        ref = np.array([m.free_closure(sigma)[n] for n in m.underactuated])
        assert np.abs(q - ref).max() < 0.02, (sigma, m.underactuated[int(np.argmax(np.abs(q - ref)))])
        assert np.abs(dq).max() < 0.05
        # matched halves follow their partners
        names, qa, _, _ = em.joint_state()
        qd = dict(zip(names, qa))
        for mm, u in m.matched_to.items():
            assert abs(qd[mm] - qd[u]) < 0.005
        assert qd[m.synergy_joint] == pytest.approx(sigma, abs=0.01)


def test_2016_parameters_settle_each_flexion_joint_at_0439(client, tmp_path):
    text = softhand.generate(softhand.SoftHandParams.original_2016())
    m = load_hand_model(write_urdf(text, 'h16', tmp_path))
    em = HandEmulator(client, m, TILTED)
    em.command_synergy(1.0)
    run(em, 1.5)
    q, _ = u_state(em)
    flex = [k for k, n in enumerate(m.underactuated) if 'abd' not in n]
    assert np.abs(q[flex] - 0.439).max() < 0.02


def _static_cylinder(cid, em, radius=0.03):
    """A fixed cylinder (mass 0) where the closing SoftHand's fingers meet it."""
    h = em.grasp_frame_pose()
    centre = h.transform_points([0.0, 0.045, radius + 0.004])
    col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=radius, height=0.2, physicsClientId=cid)
    r = h.rotation()
    t = np.eye(4)
    t[:3, :3] = np.column_stack([r[:, 1], r[:, 2], r[:, 0]])      # cylinder axis along x_H
    axis_q = Pose.from_matrix(t)
    return pb.createMultiBody(0.0, col, basePosition=centre.tolist(),
                              baseOrientation=axis_q.quaternion.tolist(), physicsClientId=cid)


def test_contact_torques_match_pybullet_jacobians(client):
    m = load_hand_model('softhand')
    em = HandEmulator(client, m, TILTED)
    _static_cylinder(client, em)
    em.command_synergy(1.0)
    run(em, 0.6)
    h = em.hand
    em.control_step()
    mine = em.compute_contact_torques()
    assert np.abs(mine).max() > 0.01                       # fingers do press on the cylinder
    states = h.joint_states(h.movable)
    q_all = [s[0] for s in states]
    pos, orn = pb.getBasePositionAndOrientation(h.body, physicsClientId=client)
    r_base = Pose(pos, orn).rotation()
    tau = np.zeros(len(h.movable))
    for c in h.contacts():
        if c[3] < 0:
            continue
        st = pb.getLinkState(h.body, c[3], computeForwardKinematics=0, physicsClientId=client)
        local = Pose(st[4], st[5]).inverse().transform_points(c[5])
        jl, ja = h.jacobian(c[3], q_all, local.tolist())
        tau += np.array(jl)[:, 6:].T @ (r_base.T @ np.array(physics.contact_force_on_a(c)))
    col = {i: k for k, i in enumerate(h.movable)}
    ref = []
    for u in m.underactuated:
        halves = [u] + [mm for mm, uu in m.matched_to.items() if uu == u]
        ref.append(np.mean([tau[col[h.joint_index[j]]] for j in halves]))
    # 1e-3 relative: the reference's Jacobians are taken at the joint angles after the step, the contacts
    # were solved at the cached frames before it; pressed on this fixed cylinder the palm servo trembles
    # at ~1-2 cm/s with 35 solver iterations (~3e-4 relative, 2e-5 at 50); a wrong formula is off by 10 %+
    assert np.abs(mine - np.array(ref)).max() < 1e-3 * max(1.0, np.abs(ref).max())


def test_equilibrium_in_contact(client):
    """At rest in contact R^T f - E (q - q_rest) + tau_c is within 5 % of the torques' size (joints whose
    spring target is not clamped at a limit)."""
    m = load_hand_model('softhand')
    em = HandEmulator(client, m, TILTED)
    _static_cylinder(client, em)
    em.command_synergy(1.0)
    run(em, 1.5)
    res, size = [], []
    for _ in range(20):                     # average over 0.2 s of rest
        em.control_step()
        q, dq = u_state(em)
        f = np.array(em.tendon_force)
        drive = m.R.T @ f
        spring = m.E @ (q - m.q_rest)
        res.append(drive - spring + em.contact_torques)
        size.append(np.abs(drive) + np.abs(spring) + np.abs(em.contact_torques))
    res, size = np.mean(res, axis=0), np.mean(size, axis=0)
    target = m.q_rest + np.linalg.solve(m.E, m.R.T @ np.array(em.tendon_force))
    free = (target < m.upper_u - 0.011) & (target > m.lower_u + 0.011)
    touched = free & (np.abs(em.contact_torques) > 0.01)
    assert touched.sum() >= 3
    assert np.linalg.norm(res[free]) <= 0.05 * np.linalg.norm(size[free])


def test_the_law_is_adaptive_synergys_eq_4(client):
    """The tendon force the emulator applied in a substep in contact is AdaptiveSynergy's eq. 4,
    f = A tau_c + B s, at that substep's synergy joint angle and contact torques (the emulator writes
    the law through hand.synergy.SubstepLaw, plain lists for speed; this pins it to the reference
    implementation)."""
    m = load_hand_model('softhand')
    em = HandEmulator(client, m, TILTED)
    _static_cylinder(client, em)
    em.command_synergy(0.7)                   # closed on the cylinder below the tendon's f_max
    run(em, 1.0)
    checked = 0
    for _ in range(10):
        em.control_step()
        q = em._q                              # the joint positions the last substep's law used
        sigma = [q[p] for p in em._a_pos]
        tau_c = em.contact_torques             # the tau_c that law used
        f_ref = m.synergy.tendon_force(sigma, tau_c)
        f = np.array(em.tendon_force)
        inside = (f_ref > 0) & (f_ref < np.array(em.law.f_max))   # off the tendon clamp
        np.testing.assert_allclose(f[inside], f_ref[inside], rtol=1e-9, atol=1e-9)
        checked += int(inside.sum())
        assert np.abs(tau_c).max() > 0.01      # in contact: the A tau_c term counts
    assert checked >= 5


def test_sigma_command_clamps(client):
    em = HandEmulator(client, load_hand_model('threefinger'), TILTED)
    em.command_synergy(2.5)
    assert em.sigma_command == 1.0
    em.command_synergy(float('nan'))
    assert em.sigma_command == 1.0
    em.command_synergy(-3)
    assert em.sigma_command == 0.0


def test_wrist_follows_smooth_path(client):
    em = HandEmulator(client, load_hand_model('softhand'), TILTED)
    goal = Pose(TILTED.position + [0.1, -0.05, 0.2], pb.getQuaternionFromEuler([0.0, 0.0, 0.5]))
    em.command_wrist(goal, duration=0.5)
    heights = []
    for _ in range(60):
        em.control_step()
        heights.append(em.base_pose().position[2])
    assert np.all(np.diff(heights) > -1e-4)                          # monotonic, no jumps
    assert np.max(np.diff(heights)) < 0.2 / 0.5 * 2.1 * em.control_dt  # min-jerk peak speed 1.875x mean
    end = em.base_pose()
    assert np.linalg.norm(end.position - goal.position) < 2e-3
    assert abs(np.dot(end.quaternion, goal.quaternion)) > math.cos(0.01)
    with pytest.raises(TypeError):
        em.command_wrist([0, 0, 1])


def test_deterministic_trajectories():
    traces = []
    for _ in range(2):
        cid = physics.make_client()
        try:
            em = HandEmulator(cid, load_hand_model('softhand'), TILTED)
            _static_cylinder(cid, em)
            em.command_synergy(1.0)
            trace = []
            for _ in range(40):
                em.control_step()
                trace.append(em.joint_state()[1])
            traces.append(np.array(trace))
        finally:
            physics.disconnect(cid)
    assert np.array_equal(traces[0], traces[1])


def test_blown_up_simulation_raises(client):
    em = HandEmulator(client, load_hand_model('softhand'), TILTED)
    h = em.hand
    pb.resetJointState(h.body, h.joint_index['soft_hand_index_abd_joint'], 0.0, 500.0, physicsClientId=client)
    with pytest.raises(SimulationExploded, match='exploded'):
        em.control_step()


def test_configuration_dependent_transmission_hook(client):
    """R(q) reaches the law: doubling R halves D (D = E^-1 R^T (R E^-1 R^T)^-1 sigma_scaling)."""
    m = load_hand_model('threefinger')
    em = HandEmulator(client, m, TILTED, R_of_q=lambda q_u: 2.0 * m.R)
    em.command_synergy(1.0)
    run(em, 1.2)
    q, _ = u_state(em)
    ref = np.array([m.free_closure(1.0)[n] for n in m.underactuated])
    assert np.abs(q - 0.5 * ref).max() < 0.02


def test_law_contact_term_is_A_tau_c(client):
    """The law's per-link shortcut M . U_L - F . V_L equals A tau_c formed joint by joint, on the same
    contacts and joint axes; a 5-substep geometry refresh stays within 2 % of re-reading every substep."""
    m = load_hand_model('softhand')
    em = HandEmulator(client, m, TILTED)
    _static_cylinder(client, em)
    em.command_synergy(1.0)
    run(em, 0.3)                                 # still closing: the axes move between refreshes
    cmap = em.contact_map
    per_link = cmap.link_wrenches()
    assert per_link
    short = cmap.weighted(per_link)
    full = np.array(em.law.A) @ np.array(cmap.tau_c_from(per_link))
    assert np.allclose(short, full, rtol=1e-9, atol=1e-12)
    assert abs(full[0]) > 0.05
    cmap.expire()                                 # re-read the axes now, then 4 substeps on that cache
    cmap.weighted(per_link)
    for _ in range(4):
        em._substep()
    per_link = cmap.link_wrenches()
    stale = cmap.weighted(per_link)[0]
    cmap.expire()
    fresh = cmap.weighted(per_link)[0]
    assert stale != fresh                         # the cache was in use
    assert abs(stale - fresh) <= 0.02 * abs(fresh)
    with pytest.raises(ValueError, match='geometry_refresh'):
        HandEmulator(client, m, TILTED, geometry_refresh=0)
