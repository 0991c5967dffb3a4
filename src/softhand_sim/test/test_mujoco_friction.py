"""pybullet's product friction rule in MuJoCo worlds (engine/mujoco_friction)."""

import itertools

import numpy as np
import pytest

from softhand_sim.emulator.hand_emulator import HandEmulator
from softhand_sim.engine import make_world
from softhand_sim.engine.mujoco_friction import (
    BODY,
    HAND,
    STATIC,
    FrictionGeom,
    explicit_pairs,
    geom_settings,
    reference_friction,
)
from softhand_sim.engine.mujoco_spawn import HAND_CONTYPE
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose


def mujoco_coefficient(a, b, settings, pairs):
    """The coefficient MuJoCo gives a contact of geoms a and b: an explicit pair's, else the
    higher-priority geom's, else the larger."""
    for x, y, mu in pairs:
        if {x, y} == {a.name, b.name}:
            return mu
    (fa, pa), (fb, pb) = settings[a.name], settings[b.name]
    if pa != pb:
        return fa if pa > pb else fb
    return max(fa, fb)


@pytest.mark.parametrize('body_mus', [(0.8, 0.8, 0.8), (1.0,), (0.8, 0.8, 0.5), (0.3, 0.9), ()])
def test_every_contact_gets_the_product_of_its_two_coefficients(body_mus):
    geoms = [FrictionGeom('plane', STATIC, 0, 0.5), FrictionGeom('board', STATIC, 1, 0.7),
             FrictionGeom('finger', HAND, 2, 1.3), FrictionGeom('palm', HAND, 2, 1.6)]
    for k, mu in enumerate(body_mus):
        geoms += [FrictionGeom(f'o{k}_a', BODY, 10 + k, mu), FrictionGeom(f'o{k}_b', BODY, 10 + k, mu)]
    mu_ref = reference_friction(geoms)
    settings = {n: (f, p) for n, f, p in geom_settings(geoms, mu_ref)}
    pairs = explicit_pairs(geoms, mu_ref)
    assert len({frozenset(p[:2]) for p in pairs}) == len(pairs)
    for a, b in itertools.combinations(geoms, 2):
        if a.owner == b.owner or {a.role, b.role} in ({STATIC}, {HAND}):
            continue   # one body's own geoms, two statics or two hand geoms never touch
        assert mujoco_coefficient(a, b, settings, pairs) == pytest.approx(a.mu * b.mu), (a, b)
    # the common case needs no explicit pair beyond the hand's with the statics
    if len(set(body_mus)) <= 1:
        assert len(pairs) == 2 * 2


def test_reference_friction_is_the_one_most_bodies_share():
    def g(owner, mu):
        return FrictionGeom(f'g{owner}', BODY, owner, mu)

    assert reference_friction([g(1, 0.5), g(2, 0.8), g(3, 0.8)]) == 0.8
    assert reference_friction([g(1, 0.5), g(2, 0.8)]) == 0.5      # a tie: the first body's
    assert reference_friction([FrictionGeom('p', STATIC, 0, 0.5)]) == 1.0


def test_mujoco_contacts_carry_pybullets_coefficients():
    """In a compiled world the solver's coefficients are pybullet's: a box resting on the plane at
    0.8 x 0.5; every hand geom outranks the box with mu_h x 0.8 (finger 1.3, palm 1.6) and meets the
    plane through a pair at mu_h x 0.5."""
    w = make_world('mujoco')
    try:
        plane = w.load_plane(0.5)
        em = HandEmulator(w, load_hand_model('softhand'), Pose((0.0, 0.0, 0.3)))
        box = w.spawn_primitive('box', (0.1, 0.1, 0.1), 0.5, Pose((0.0, 0.0, 0.05)), friction=0.8)
        for _ in range(50):
            w.step()
        m, d = w.compiled()
        owner = w.geom_handle
        resting = {round(float(d.contact[i].friction[0]), 9) for i in range(d.ncon)
                   if {int(owner[d.contact[i].geom1]), int(owner[d.contact[i].geom2])} == {plane, box}}
        assert resting == {0.4}
        plane_geom, box_geom = int(np.flatnonzero(owner == plane)[0]), int(np.flatnonzero(owner == box)[0])
        pairs = {frozenset((int(a), int(b))): float(f)
                 for a, b, f in zip(m.pair_geom1, m.pair_geom2, m.pair_friction[:, 0])}
        hand = np.flatnonzero(m.geom_contype == HAND_CONTYPE)
        assert len(hand) >= 16 and len(pairs) == len(hand)   # the palm and the phalanges
        for g in hand.tolist():
            mu_h = float(m.geom_friction[g, 0]) / 0.8
            assert mu_h == pytest.approx(1.3) or mu_h == pytest.approx(1.6)
            assert m.geom_priority[g] > m.geom_priority[box_geom]
            assert pairs[frozenset((g, plane_geom))] == pytest.approx(mu_h * 0.5)
        em.close()
    finally:
        w.close()
