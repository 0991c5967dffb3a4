"""A hand in a MuJoCo world, built from the same URDF and synergy block as on pybullet (a HandModel).

The measured settings (a probe of this hand, MuJoCo 4.0):
- the palm is a free body held to its target by a weld to a mocap body; the default weld let the palm sag
  10-19 mm under a grasp, so the weld gets solimp (0.999, 0.9999, 0.001) and solref (0.005, 1);
- the matched half of each rolling pair follows its partner by a joint equality with the same stiff
  solimp (5e-4 rad mismatch; 0.04 rad with the defaults); both halves get the pair's torque;
- gravcomp = 1 on the hand's bodies: the engine compensates gravity, G(q) of the law is 0 here;
- joint stiffness and damping are 3-vectors in 4.0 ([k, 0, 0]);
- the virtual synergy joint (the wire) is no body here: its angle is a rate-limited servo state, as
  pybullet's position motor moves it.
Indices are pybullet-like: joint k of the model's kinematic order is joint index k and the index of its
child link, the base link is -1.
"""

from __future__ import annotations

import mujoco as mj
import numpy as np

from softhand_sim.engine.mujoco_engine import PHYSICS_DT
from softhand_sim.engine.mujoco_spawn import wxyz
from softhand_sim.poses import Pose

WELD_SOLREF = (0.005, 1.0)
STIFF_SOLIMP = (0.999, 0.9999, 0.001, 0.5, 2.0)
_NO_REACTION = (0.0,) * 6


class MujocoHand:
    """The HandBody protocol (engine/world.py) on MuJoCo. base_servo and the servo's force bounds are
    pybullet's: here the weld holds the palm (its stiffness above)."""

    gravity_in_engine = True      # gravcomp: the law adds no G(q)

    def __init__(self, world, handle: int, model, base_pose: Pose, friction=None, base_servo: str = 'force'):
        self.world, self.body, self.model = world, handle, model
        self.base_servo = base_servo
        self.pfx = f'h{handle}_'
        self.joint_index, self.link_index = {}, {model.base_link: -1}
        self.movable, self._servo = [], {}     # servo: joint index -> [q, dq, target, v_max, gain]
        order = model._order
        for k, j in enumerate(order):
            self.joint_index[j.name] = k
            self.link_index[j.child] = k
            if j.type != 'fixed':
                self.movable.append(k)
        self.link_name = {v: k for k, v in self.link_index.items()}
        self._actuated = {self.joint_index[a] for a in model.actuated}
        for k in self._actuated:
            self._servo[k] = [0.0, 0.0, 0.0, 0.0, 0.0]
        self._build(world.spec, base_pose, friction if friction is not None else model.link_friction)

    # ---- model --------------------------------------------------------------------------------------
    def _build(self, spec, base_pose: Pose, friction: dict) -> None:
        m, p = self.model, self.pfx
        pos, quat = base_pose.position.tolist(), wxyz(base_pose.quaternion)
        self._mocap_name = p + 'target'
        spec.worldbody.add_body(name=self._mocap_name, mocap=True, pos=pos, quat=quat)
        # the palm roots the hand's tree: never asleep, whatever it holds
        palm = spec.worldbody.add_body(name=p + m.base_link, pos=pos, quat=quat, gravcomp=1.0,
                                       sleep=mj.mjtSleepPolicy.mjSLEEP_NEVER)
        bodies = {m.base_link: palm}
        bodies[m.base_link].add_freejoint(name=p + 'free')
        self._inertial(bodies[m.base_link], m.base_link)
        wire = {j.child for j in m._order if j.name in m.actuated}
        for j in m._order:
            if j.child in wire:
                continue                      # the virtual wire: a servo state, not a body
            t = Pose.from_matrix(j.T_origin)
            b = bodies[j.parent].add_body(name=p + j.child, pos=t.position.tolist(), quat=wxyz(t.quaternion),
                                          gravcomp=1.0)
            bodies[j.child] = b
            self._inertial(b, j.child)
            if j.type in ('revolute', 'continuous'):
                kw = {'range': [j.lower, j.upper], 'limited': mj.mjtLimited.mjLIMITED_TRUE} \
                    if j.type == 'revolute' else {}
                b.add_joint(name=p + j.name, type=mj.mjtJoint.mjJNT_HINGE, axis=j.axis.tolist(),
                            damping=[j.damping, 0.0, 0.0], **kw)
            elif j.type != 'fixed':
                raise ValueError(f'joint {j.name}: type {j.type!r} is not supported on MuJoCo')
        for name, b in bodies.items():
            for k, (kind, size, t) in enumerate(m.links[name].shapes):
                s = Pose.from_matrix(t)
                self.world.add_hand_geom(b, self.body, kind, size, friction.get(name, 1.0),
                                         s.position.tolist(), s.quaternion.tolist(), f'{p}{name}_{k}')
        spec.add_equality(name=p + 'weld', type=mj.mjtEq.mjEQ_WELD, objtype=mj.mjtObj.mjOBJ_BODY,
                          name1=p + m.base_link, name2=self._mocap_name,
                          data=[0.0] * 6 + [1.0, 0.0, 0.0, 0.0, 1.0, 0.0], solref=list(WELD_SOLREF),
                          solimp=list(STIFF_SOLIMP))
        for mm, u in m.matched_to.items():    # q_m = q_u
            spec.add_equality(name=p + mm + '_pair', type=mj.mjtEq.mjEQ_JOINT,
                              objtype=mj.mjtObj.mjOBJ_JOINT, name1=p + mm, name2=p + u,
                              data=[0.0, 1.0] + [0.0] * 10, solimp=list(STIFF_SOLIMP))
        self._body_names = list(bodies)

    def _inertial(self, body, link: str) -> None:
        lk = self.model.links[link]
        i = lk.inertia
        body.mass = max(float(lk.mass), 1e-6)
        body.ipos = lk.com.tolist()
        body.fullinertia = [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]
        body.explicitinertial = True

    def resolve(self, model, data) -> None:
        """Addresses in a (re)compiled model (called by the world after every compile)."""
        self._m, self._d = model, data
        p = self.pfx
        self._mocap = int(model.body_mocapid[model.body(self._mocap_name).id])
        self._palm = model.body(p + self.model.base_link).id
        free = model.joint(p + 'free').id
        self._qa, self._da = int(model.jnt_qposadr[free]), int(model.jnt_dofadr[free])
        self._qadr, self._dadr, self._bid = {}, {}, {-1: self._palm}
        for name, k in self.joint_index.items():
            child = self.model.joints[name].child
            if k in self._actuated:
                self._bid[k] = self._palm
                continue
            self._bid[k] = model.body(p + child).id
            if k in self.movable:
                jid = model.joint(p + name).id
                self._qadr[k], self._dadr[k] = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
        body_link = {v: k for k, v in self._bid.items() if k not in self._actuated}
        self.link_of_geom = [body_link.get(b, -1) for b in model.geom_bodyid.tolist()]
        self._hand_bodies = [model.body(p + n).id for n in self._body_names]
        self._dof_cache, self._state_cache, self._frame_cache = {}, {}, {}

    # ---- world hooks --------------------------------------------------------------------------------
    def pre_step(self) -> None:
        """The synergy servo's substep: toward its target at gain / dt, at most v_max (pybullet's
        position motor on the wire joint)."""
        for s in self._servo.values():
            v = s[4] * (s[2] - s[0]) / PHYSICS_DT
            v = max(-s[3], min(s[3], v))
            s[0] += v * PHYSICS_DT
            s[1] = v

    def snapshot(self):
        return {k: list(v) for k, v in self._servo.items()}

    def restore(self, snap) -> None:
        self._servo = {k: list(v) for k, v in snap.items()}

    # ---- base ---------------------------------------------------------------------------------------
    def reset_base(self, pose: Pose) -> None:
        d = self.world.compiled()[1]
        q = wxyz(pose.quaternion)
        d.qpos[self._qa:self._qa + 3] = pose.position
        d.qpos[self._qa + 3:self._qa + 7] = q
        d.qvel[self._da:self._da + 6] = 0.0
        d.mocap_pos[self._mocap] = pose.position
        d.mocap_quat[self._mocap] = q
        self.world._stale = True

    def move_base(self, position, quaternion) -> None:
        d = self._d
        d.mocap_pos[self._mocap] = position
        d.mocap_quat[self._mocap] = wxyz(quaternion)

    def servo_base(self) -> None:
        """The weld holds the palm: nothing to apply."""

    def base_pose_raw(self) -> tuple:
        q = self.world.compiled()[1].qpos[self._qa:self._qa + 7].tolist()
        return (q[0], q[1], q[2]), (q[4], q[5], q[6], q[3])

    def base_velocity(self) -> tuple:
        d = self.world.compiled()[1]
        v = d.qvel[self._da:self._da + 6]
        r = Pose((0, 0, 0), self.base_pose_raw()[1]).rotation()
        return tuple(v[:3].tolist()), tuple((r @ v[3:6]).tolist())

    # ---- joints -------------------------------------------------------------------------------------
    def joint_positions_velocities(self, indices) -> tuple:
        """(q, dq) lists of the joints at indices (joint_states' first two columns)."""
        qadr, dadr, servos, plain = self._plan(indices)
        d = self._d
        q, dq = d.qpos[qadr].tolist(), d.qvel[dadr].tolist()
        for p, k in servos:
            s = self._servo[k]
            q.insert(p, s[0])
            dq.insert(p, s[1])
        if self.world.diverged:               # MuJoCo reset a blown-up state: report it as blown up
            dq = [float('nan')] * len(dq)
        return q, dq

    def _plan(self, indices) -> tuple:
        """qpos and dof addresses of the physical joints among indices, and the servo positions."""
        key = tuple(indices)
        plan = self._state_cache.get(key)
        if plan is None:
            movable = [(p, k) for p, k in enumerate(indices) if k not in self._servo]
            plan = self._state_cache[key] = (np.array([self._qadr[k] for _, k in movable], dtype=int),
                                             np.array([self._dadr[k] for _, k in movable], dtype=int),
                                             [(p, k) for p, k in enumerate(indices) if k in self._servo],
                                             len(movable) == len(indices))
        return plan

    def joint_states(self, indices) -> list:
        qadr, dadr, servos, plain = self._plan(indices)
        d = self._d
        q, dq = d.qpos[qadr].tolist(), d.qvel[dadr].tolist()
        if self.world.diverged:               # MuJoCo reset a blown-up state: report it as blown up
            dq = [float('nan')] * len(dq)
        out = [(a, b, _NO_REACTION, 0.0) for a, b in zip(q, dq)]
        if not plain:
            for p, k in servos:
                s = self._servo[k]
                out.insert(p, (s[0], s[1] if not self.world.diverged else float('nan'), _NO_REACTION, 0.0))
        return out

    def reset_joints(self, q: dict) -> None:
        d = self.world.compiled()[1]
        for name, v in q.items():
            k = self.joint_index[name]
            if k in self._servo:
                s = self._servo[k]
                s[0], s[1] = float(v), 0.0
            else:
                d.qpos[self._qadr[k]] = float(v)
                d.qvel[self._dadr[k]] = 0.0
        self.world._stale = True

    def apply_torques(self, indices, torques) -> None:
        key = tuple(indices)
        dofs = self._dof_cache.get(key)
        if dofs is None:
            dofs = self._dof_cache[key] = np.array([self._dadr[k] for k in indices], dtype=int)
        self._d.qfrc_applied[dofs] = torques

    def position_motor(self, index: int, target: float, force: float, max_velocity: float,
                       gain: float = 0.1) -> None:
        s = self._servo[index]
        s[2], s[3], s[4] = float(target), float(max_velocity), float(gain)

    def compensate_gravity(self, on: bool) -> None:
        """gravcomp on the hand's bodies (the engine's gravity compensation, eq. 6's G(q))."""
        self.world.compiled()[0].body_gravcomp[self._hand_bodies] = 1.0 if on else 0.0

    def gravity_torques(self, q_all, base_quat) -> tuple:
        """Zero: gravcomp already compensates the hand's gravity (compensate_gravity)."""
        return (0.0,) * len(q_all)

    # ---- links and contacts -------------------------------------------------------------------------
    def link_frames(self, indices) -> list:
        """Link frames of the last step (the frames its contacts were found with): (position, xyzw)."""
        key = tuple(indices)
        bids = self._frame_cache.get(key)
        if bids is None:
            bids = self._frame_cache[key] = np.array([self._bid[i] for i in indices], dtype=int)
        d = self._d
        return [(tuple(p), (q[1], q[2], q[3], q[0]))
                for p, q in zip(d.xpos[bids].tolist(), d.xquat[bids].tolist())]

    def contacts(self) -> tuple:
        return self.world.contact_points(self.body, None, self.link_of_geom)

    def contact_force_reader(self, indices):
        """A function giving J^T f of the last step's contacts at the dofs of these joints (the
        generalized forces the contacts put on them; the contact-torque map's input)."""
        indices, forces, resolved = list(indices), self.world.contact_generalized_forces, [None, None]

        def read() -> np.ndarray:
            g = forces()                      # compiles a changed model first
            if resolved[0] is not self._m:    # dof addresses of this compile
                resolved[:] = self._m, np.array([self._dadr[k] for k in indices], dtype=int)
            return g[resolved[1]]
        return read

    def close(self) -> None:
        """Nothing of its own to release (the bodies belong to the world)."""
