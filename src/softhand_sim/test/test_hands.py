import re

import pybullet as pb
import pytest

from softhand_sim.hand import HAND_NAMES, hand_urdf_path, softhand, write_urdf
from softhand_sim.hand.model import load_hand_model


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv('SOFTHAND_CACHE', str(tmp_path))


def test_urdf_generated_into_cache_and_refreshed_when_stale(tmp_path):
    path = hand_urdf_path('softhand')
    assert path.parent == tmp_path / 'hands' and path.exists()
    good = path.read_text()
    path.write_text('<robot name="stale"/>')
    assert hand_urdf_path('softhand').read_text() == good
    with pytest.raises(ValueError, match='unknown hand'):
        hand_urdf_path('nohand')
    with pytest.raises(ValueError, match='bad hand file name'):
        write_urdf(good, '../escape')


def test_softhand_structure_names_limits_and_mass():
    m = load_hand_model(hand_urdf_path('softhand'))
    assert (len(m.underactuated), len(m.matched), m.actuated) == (19, 14, ['soft_hand_synergy_joint'])
    assert len(m.movable_joints) == 34
    assert m.limits['soft_hand_synergy_joint'] == (0.0, 1.0)
    for name in m.underactuated + m.matched:
        pattern = r'soft_hand_(thumb|index|middle|ring|little)_(abd|inner|middle|outer)_joint(_mimic)?'
        assert re.fullmatch(pattern, name)
    assert not any('thumb_middle' in n for n in m.underactuated)
    # every matched half is the kinematic parent of the underactuated half it follows (a rolling pair);
    # each follows a different one (the 2016 code mapped by position, and reset its counter in the loop)
    assert len(set(m.m_to_u.tolist())) == 14
    assert [m.underactuated[k] for k in m.m_to_u] == [m.matched_to[mm] for mm in m.matched]
    for mm, u in m.matched_to.items():
        assert u + '_mimic' == mm
        assert m.joints[u].parent == m.joints[mm].child
        assert m.limits[u] == m.limits[mm] == pytest.approx((0.0, 0.7854))
    assert m.limits['soft_hand_thumb_abd_joint'] == pytest.approx((0.0, 1.5708))
    assert m.limits['soft_hand_index_abd_joint'] == pytest.approx((-0.5236, 0.5236))
    assert 0.25 <= m.mass <= 1.0            # within 2x of the real 0.5 kg
    assert m.links['palm_link'].mass == pytest.approx(0.228)
    assert m.link_friction['palm_link'] == pytest.approx(1.6)
    assert m.link_friction['index_distal'] == pytest.approx(1.3)


def test_both_hands_load_in_pybullet_with_matching_joints():
    for name in HAND_NAMES:
        m = load_hand_model(hand_urdf_path(name))
        cid = pb.connect(pb.DIRECT)
        try:
            body = pb.loadURDF(str(m.urdf_path), flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
            names = {pb.getJointInfo(body, i, physicsClientId=cid)[1].decode()
                     for i in range(pb.getNumJoints(body, physicsClientId=cid))}
            assert names == set(m.joints)
            total = sum(pb.getDynamicsInfo(body, i, physicsClientId=cid)[0] for i in range(-1, len(names)))
            assert total == pytest.approx(m.mass, rel=1e-6)
        finally:
            pb.disconnect(cid)


def test_2016_parameters_reproduce_the_reference_transmission(tmp_path):
    text = softhand.generate(softhand.SoftHandParams.original_2016())
    m = load_hand_model(write_urdf(text, 'softhand_2016', tmp_path))
    r = dict(zip(m.underactuated, m.R[0]))
    abd = [r[f'soft_hand_{f}_abd_joint'] for f in ('thumb', 'index', 'middle', 'ring', 'little')]
    assert abd == pytest.approx([1.3, -0.2, 0.001, 0.2, 0.4])
    assert all(v == 1.0 for n, v in r.items() if 'abd' not in n)
    assert float((m.R @ m.R.T)[0, 0]) == pytest.approx(15.93, abs=0.005)
    assert (m.sigma_scaling[0], m.effort_scaling) == (7.0, -1.0)
    team = load_hand_model(hand_urdf_path('softhand'))
    assert float((team.R @ team.R.T)[0, 0]) == pytest.approx(1.0)       # the team normalised R
    assert team.params_hash != m.params_hash and len(team.params_hash) == 64


def test_threefinger_has_its_own_synergy_block():
    m = load_hand_model(hand_urdf_path('threefinger'))
    assert len(m.underactuated) == 6 and m.matched == []
    assert list(m.E.diagonal()) == [1.0, 2.0] * 3
