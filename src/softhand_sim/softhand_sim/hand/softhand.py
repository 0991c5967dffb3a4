"""The Pisa/IIT SoftHand (right hand) as URDF generated from parameters.

Kinematics, limits, sizes and masses follow ../shared/reference/softhand_model.md (public ROS model).
Frames: palm_link has x = palm normal (out of the palm, the side the fingers flex to), y = across the
fingers (index side +y), z = along the fingers. Each finger frame has x along the finger and flexes about
-y toward its +z. Every flexion joint is a rolling (Hillberry) pair: a matched half
``..._joint_mimic`` (child: a light "fake" link) followed by the underactuated half ``..._joint``
(child: the phalanx with collision geometry). 19 underactuated + 14 matched + 1 synergy joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from softhand_sim.hand import urdf_builder as ub

FINGERS = ('thumb', 'index', 'middle', 'ring', 'little')

# abduction joints in the palm frame: origin xyz, rpy, axis, limits (softhand_model.md, Kinematics)
ABD = {
    'thumb': ((0.00567, 0.02962, 0.05531), (0.0, -0.38397, 1.5708), (0, 0, -1), (0.0, 1.5708)),
    'index': ((-0.0033, 0.0195, 0.0937), (1.5708, -1.48353, 1.5708), (0, 0, 1), (-0.5236, 0.5236)),
    'middle': ((-0.0033, 0.0, 0.1007), (3.141592, -1.5708, 0.0), (0, 0, 1), (-0.5236, 0.5236)),
    'ring': ((-0.0033, -0.0195, 0.0937), (-1.5708, -1.51844, -1.5708), (0, 0, 1), (-0.5236, 0.5236)),
    'little': ((-0.0033, -0.039, 0.0837), (-1.5708, -1.48353, -1.5708), (0, 0, 1), (-0.5236, 0.5236)),
}
FLEX_LIMIT = (0.0, 0.7854)   # each half of a rolling pair: the pair spans 0..90 deg


@dataclass
class SoftHandParams:
    """Every number the generated SoftHand depends on. Defaults: the 2016 team's final synergy values
    (thumb_abd R 2.5, index_abd +0.2, R normalised to unit norm, sigma_scaling 3.0, effort_scaling -0.5)."""

    R_abd: dict = field(default_factory=lambda: {'thumb': 2.5, 'index': 0.2, 'middle': 0.001,
                                                 'ring': 0.2, 'little': 0.4})
    R_flex: float = 1.0
    normalize_R: bool = True
    E: float = 1.0                 # joint stiffness, N m/rad, every underactuated joint
    sigma_scaling: float = 3.0     # the paper's sigma_scaling (2016 'synergy_reduction')
    effort_scaling: float = -0.5
    sigma_offset: float = 0.0
    tendon_force_cap: float = 1.6  # tendon force cap as a multiple of the free-closure force at sigma = 1
    # masses (kg): realistic values of the real hand
    m_palm: float = 0.228
    m_knuckle: float = 0.009
    m_phalanx: float = 0.005
    m_tip: float = 0.010
    m_fake: float = 0.002          # the massless 'fake' link of a rolling pair, made light but not zero
    inertia_inflation: float = 3.0  # link inertias x3, like motor armature (synergy_emulation.md, setting 2)
    inertia_min: float = 1e-5       # kg m^2 floor (dominates for phalanges and rolling-joint links; with
    #                                 1e-6 grasps exploded and the thumb trembled at 0.3-1.2 rad/s)
    damping: float = 0.005          # N m s/rad, explicit joint damping: stable below about 2 I / dt
    # geometry (m)
    knuckle_len: float = 0.013      # abduction joint to the first rolling pair (finger length 0.091)
    half1: float = 0.009            # matched half: to the fake link
    half2: float = 0.013            # underactuated half: fake link to the next pair
    tip_len: float = 0.025
    finger_width: float = 0.014
    finger_thick: float = 0.016
    palm_size: tuple = (0.028, 0.088, 0.095)      # x thickness, y width, z length (up to the knuckles)
    palm_center: tuple = (-0.010, -0.006, 0.0575)  # inner surface x = 0.004, level with the fingers
    friction_finger: float = 1.3
    friction_palm: float = 1.6

    @classmethod
    def original_2016(cls) -> SoftHandParams:
        """The original emulator's synergy values: R thumb 1.3, index -0.2, not normalised, 7.0, -1.0."""
        return cls(R_abd={'thumb': 1.3, 'index': -0.2, 'middle': 0.001, 'ring': 0.2, 'little': 0.4},
                   normalize_R=False, sigma_scaling=7.0, effort_scaling=-1.0)


def _phalanges(finger: str) -> list:
    return ['inner', 'outer'] if finger == 'thumb' else ['inner', 'middle', 'outer']


def _link_name(finger: str, stage: str) -> str:
    return {'inner': f'{finger}_proximal', 'middle': f'{finger}_middle', 'outer': f'{finger}_distal'}[stage]


def generate(p: SoftHandParams | None = None) -> str:
    """The SoftHand URDF text for parameters p (default SoftHandParams())."""
    # the hand written out link by link (palm, then each finger's chain), as a URDF reads: one
    # function so that the kinematic tree stays visible in one place
    p = p or SoftHandParams()
    infl, imin = p.inertia_inflation, p.inertia_min
    w, t = p.finger_width, p.finger_thick
    palm = ub.Link('palm_link', p.m_palm, ub.box_inertia(p.m_palm, p.palm_size, infl, imin),
                   com=p.palm_center, shapes=[ub.Shape('box', p.palm_size, p.palm_center)],
                   color='0.25 0.25 0.25 1')
    wire = ub.Link('invisible_wire_link', 0.001, (1e-6, 1e-6, 1e-6))
    links = [palm, wire]
    joints = [ub.Joint('soft_hand_synergy_joint', 'palm_link', 'invisible_wire_link', (0, 0, 0),
                       axis=(1, 0, 0), lower=0.0, upper=1.0, damping=0.0)]
    syn_joints = []
    raw_R = []
    for finger in FINGERS:
        xyz, rpy, axis, lim = ABD[finger]
        knuckle = f'{finger}_knuckle'
        ksize = (p.knuckle_len + 0.006, w, t)
        links.append(ub.Link(knuckle, p.m_knuckle, ub.box_inertia(p.m_knuckle, ksize, infl, imin),
                             com=(p.knuckle_len / 2, 0, 0),
                             shapes=[ub.Shape('box', ksize, (p.knuckle_len / 2, 0, 0))]))
        abd = f'soft_hand_{finger}_abd_joint'
        joints.append(ub.Joint(abd, 'palm_link', knuckle, xyz, rpy, axis, lim[0], lim[1], damping=p.damping))
        syn_joints.append(ub.SynergyJoint(abd, 'underactuated', E=p.E))
        raw_R.append(p.R_abd[finger])
        parent = knuckle
        if finger == 'thumb':  # thumb_inner origin and twist from the reference
            first_xyz, first_rpy = (0.0225, -0.0033, 0.0), (0.42663, 0.0, 0.0)
        else:
            first_xyz, first_rpy = (p.knuckle_len, 0.0, 0.0), (0.0, 0.0, 0.0)
        stages = _phalanges(finger)
        for k, stage in enumerate(stages):
            fake = f'{finger}_fake_link{k + 1}'
            phal = _link_name(finger, stage)
            links.append(ub.Link(fake, p.m_fake, ub.box_inertia(p.m_fake, (p.half1, w, t), infl, imin),
                                 com=(p.half1 / 2, 0, 0)))
            u_name = f'soft_hand_{finger}_{stage}_joint'
            m_name = u_name + '_mimic'
            joints.append(ub.Joint(m_name, parent, fake, first_xyz if k == 0 else (p.half2, 0, 0),
                                   first_rpy if k == 0 else (0, 0, 0), (0, -1, 0), *FLEX_LIMIT,
                                   damping=p.damping))
            last = k == len(stages) - 1
            length = p.tip_len if last else p.half2 + p.half1
            mass = p.m_tip if last else p.m_phalanx
            size = (length, w, t)
            links.append(ub.Link(phal, mass, ub.box_inertia(mass, size, infl, imin), com=(length / 2, 0, 0),
                                 shapes=[ub.Shape('box', size, (length / 2, 0, 0))]))
            joints.append(ub.Joint(u_name, fake, phal, (p.half1, 0, 0), (0, 0, 0), (0, -1, 0), *FLEX_LIMIT,
                                   damping=p.damping))
            syn_joints.append(ub.SynergyJoint(u_name, 'underactuated', E=p.E))
            syn_joints.append(ub.SynergyJoint(m_name, 'matched', follows=u_name))
            raw_R.append(p.R_flex)
            parent = phal
    norm = math.sqrt(sum(r * r for r in raw_R)) if p.normalize_R else 1.0
    u_joints = [j for j in syn_joints if j.cls == 'underactuated']
    for j, r in zip(u_joints, raw_R):
        j.R = (r / norm,)
    # free tendon force at sigma = 1 is f = sigma_scaling * (R E^-1 R^T)^-1 (eq. 4 with tau_c = 0)
    rer = sum(j.R[0] ** 2 / j.E for j in u_joints)
    f_free = p.sigma_scaling / rer
    act = ub.Actuator('soft_hand_synergy_joint', p.sigma_scaling, p.sigma_offset,
                      tendon_force_max=p.tendon_force_cap * f_free)
    friction = {'palm_link': p.friction_palm}
    friction.update({lk.name: p.friction_finger for lk in links if lk.shapes and lk.name != 'palm_link'})
    # grasp frame H: palm inner surface centre; z = palm normal (+x), x = across (+y), y = along (+z)
    h_xyz = (p.palm_center[0] + p.palm_size[0] / 2, p.palm_center[1], p.palm_center[2])
    h_rpy = ub.matrix_to_rpy([[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    block = ub.synergy_block('softhand_adaptive_synergy', [act], syn_joints, p.effort_scaling,
                             ('palm_link', h_xyz, h_rpy), friction)
    return ub.robot('softhand', links, joints, block,
                    comment='generated by softhand_sim.hand.softhand from SoftHandParams; do not edit')
