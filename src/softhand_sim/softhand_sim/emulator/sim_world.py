"""The simulated world behind sim_node, without ROS: a scene, the hand emulator, checked commands.

``SimWorld`` owns one physics world (pybullet by default, or MuJoCo) with a scene
(softhand_sim.world.scenes) and a HandEmulator; it steps one control step at a time, turns teleop
twists into a moving wrist target, and rebuilds itself on reset or after a blown-up step. The
``check_*`` functions are the documented clamps and rejections of bad commands: each returns the value
to use and the warnings to log, or raises CommandError naming the problem. No rclpy here; sim_node is
the thin ROS adapter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softhand_sim.emulator.hand_emulator import HandEmulator, SimulationExploded
from softhand_sim.engine import DEFAULT_ENGINE, check_engine, make_world, physics
from softhand_sim.hand import hand_urdf_path
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose, PoseError
from softhand_sim.world.scenes import build_scene

WORLD_FRAME = 'world'
QUAT_UNIT_TOL = 1e-3     # |q| further than this from 1 is normalised with a warning
# The wrist target never runs further than this ahead of the measured palm (a teleop target that ran
# on while the hand was blocked let the servo crush the fingers into the basket)
LEASH = 0.03             # m
LEASH_ANGLE = 0.3        # rad
# pybullet's hard joint limits are constraints of the same solver as the contacts: at 35-50 iterations
# a palm pressing fingers onto the basket rim bent them 0.5 rad past their limits (and on to 100 rad/s);
# at 100 the excess stayed below 0.02 rad. The world steps at the normal count and switches to
# CONTACT_SOLVER_ITERATIONS while the hand touches a fixture or a joint is past a limit (and BOOST_HOLD
# steps after), so free motion keeps its speed.
CONTACT_SOLVER_ITERATIONS = 100
LIMIT_TOLERANCE = 0.003  # rad past a limit that counts as passing it
BOOST_HOLD = 30          # control steps

__all__ = ['CommandError', 'SimWorld', 'SimulationExploded', 'Workspace', 'check_pose', 'check_synergy',
           'check_twist', 'WORLD_FRAME']


class CommandError(ValueError):
    """A command that cannot be used at all (non-finite, zero quaternion, unknown frame)."""


@dataclass(frozen=True)
class Workspace:
    """The box (world frame) the wrist may be commanded into; targets outside are clamped to it."""

    lo: tuple = (-1.0, -1.5, 0.02)
    hi: tuple = (2.0, 1.5, 1.5)

    def __post_init__(self):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo)) or np.any(hi <= lo):
            raise ValueError(f'workspace needs lo < hi (3 finite numbers each), got {self.lo} {self.hi}')

    @classmethod
    def from_list(cls, values) -> Workspace:
        v = [float(x) for x in values]
        if len(v) != 6:
            raise ValueError(f'workspace is [xmin, ymin, zmin, xmax, ymax, zmax], got {len(v)} numbers')
        return cls(tuple(v[:3]), tuple(v[3:]))

    def clamp(self, p) -> np.ndarray:
        return np.minimum(np.maximum(np.asarray(p, float), self.lo), self.hi)


def check_synergy(value) -> tuple:
    """(sigma, warnings). NaN/inf: CommandError (the previous command stays); outside [0, 1]: clamped."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CommandError(f'synergy command {value!r} is not a number') from None
    if not math.isfinite(v):
        raise CommandError(f'synergy command is {v}: rejected, the previous command stays')
    if v < 0.0 or v > 1.0:
        c = min(1.0, max(0.0, v))
        return c, [f'synergy command {v:g} is outside [0, 1] (0 open .. 1 closed): clamped to {c:g}']
    return v, []


def _check_frame(frame: str, allowed, what: str) -> str:
    frame = frame.lstrip('/') if isinstance(frame, str) else frame
    if frame == '':
        return WORLD_FRAME   # documented: an empty frame_id means the world frame
    if frame not in allowed:
        raise CommandError(f'{what} in frame {frame!r}: rejected, accepted frames are '
                           f'{", ".join(repr(a) for a in allowed)}')
    return frame


def check_pose(position, quaternion, frame: str, workspace: Workspace) -> tuple:
    """(Pose in the world frame, warnings) for a wrist pose command.

    Rejected: a frame other than 'world' ('' = world), non-finite numbers, a zero quaternion. Fixed with
    a warning: a non-unit quaternion (normalised), a position outside the workspace (clamped into it).
    """
    _check_frame(frame, (WORLD_FRAME,), 'wrist pose command')
    p = np.asarray(position, dtype=float)
    q = np.asarray(quaternion, dtype=float)
    if not np.all(np.isfinite(p)):
        raise CommandError(f'wrist pose command position {p.tolist()} is not finite: rejected')
    if not np.all(np.isfinite(q)):
        raise CommandError(f'wrist pose command quaternion {q.tolist()} is not finite: rejected')
    n = float(np.linalg.norm(q))
    if n < 1e-6:
        raise CommandError('wrist pose command has a zero quaternion: rejected')
    warnings = []
    if abs(n - 1.0) > QUAT_UNIT_TOL:
        warnings.append(f'wrist pose command quaternion has norm {n:.4g}: normalised')
    c = workspace.clamp(p)
    if np.any(c != p):
        warnings.append(f'wrist pose command position {np.round(p, 4).tolist()} is outside the workspace '
                        f'{list(workspace.lo)}..{list(workspace.hi)}: clamped to {np.round(c, 4).tolist()}')
    try:
        return Pose(c, q / n), warnings
    except PoseError as e:  # cannot happen after the checks above; kept as a clear message
        raise CommandError(f'wrist pose command: {e}') from None


def check_twist(linear, angular, frame: str, hand_frame: str, base: Pose, max_linear: float,
                max_angular: float) -> tuple:
    """(linear, angular in the world frame, warnings) for a wrist twist command.

    Frames: 'world' ('' = world) or the hand's base link (rotated into the world by the current base
    pose); anything else is rejected, as are non-finite numbers. Speeds above the limits are scaled
    down to them, keeping the direction.
    """
    frame = _check_frame(frame, (WORLD_FRAME, hand_frame), 'wrist twist command')
    v = np.asarray(linear, dtype=float)
    w = np.asarray(angular, dtype=float)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
        raise CommandError(f'wrist twist command {v.tolist()} {w.tolist()} is not finite: rejected')
    if frame != WORLD_FRAME:
        r = base.rotation()
        v, w = r @ v, r @ w
    warnings = []
    for name, vec, limit, unit in (('linear', v, max_linear, 'm/s'), ('angular', w, max_angular, 'rad/s')):
        peak = float(np.max(np.abs(vec)))
        if peak == 0.0:
            continue
        u = vec / peak                      # the norm of the unit-peak vector cannot overflow (1e300)
        n = float(np.linalg.norm(u))
        s = peak * n
        if s > limit:
            vec[:] = u * (limit / n)
            warnings.append(f'wrist twist command {name} speed {s:.3g} {unit} is above {limit:g}: '
                            'scaled down')
    return v, w, warnings


def _rotvec_quat(w, dt: float) -> np.ndarray:
    """Quaternion (x, y, z, w) of the rotation w * dt (w in rad/s)."""
    a = float(np.linalg.norm(w)) * dt
    if a < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    axis = np.asarray(w, float) / np.linalg.norm(w)
    return np.array([*(math.sin(0.5 * a) * axis), math.cos(0.5 * a)])


class SimWorld:
    """One physics world: a scene and the hand. Build, step, command, read, reset.

    hand: a name of softhand_sim.hand; scene: 'table' | 'shelf' | 'basket' | 'balls'; objects: ids (None = the
    scene's default set); seed: object placement; gui: open pybullet's GUI; workspace: a Workspace;
    max_linear_speed / max_angular_speed: limits of twist commands (m/s, rad/s) and the speeds of
    wrist pose paths; leash (m) / leash_angle (rad): how far the wrist target may lead the measured
    palm (a blocked hand is pressed with the servo's bounded force instead of a target running away);
    wrist_force_limit (N) / wrist_torque_limit (N m): the palm servo's force bounds (the arm's);
    solver_iterations / contact_solver_iterations: the solver's iterations normally and while the hand
    touches a fixture or a joint is past its limit. object_poses: the objects' world poses in the scene's
    order instead of the seeded placement; hand_start: the grasp frame H's world pose at the start
    instead of the scene's (both for a copy of a running world, e.g. a rehearsal). engine: 'pybullet'
    (default) or 'mujoco' (no GUI, no camera pictures there; the solver iterations are pybullet's).
    """

    def __init__(self, hand: str = 'softhand', scene: str = 'basket', objects=None, seed: int = 0,
                 gui: bool = False, workspace: Workspace | None = None, max_linear_speed: float = 0.5,
                 max_angular_speed: float = 2.0, leash: float = LEASH, leash_angle: float = LEASH_ANGLE,
                 wrist_force_limit: float = physics.BASE_FORCE_LIMIT,
                 wrist_torque_limit: float = physics.BASE_TORQUE_LIMIT,
                 solver_iterations: int = physics.SOLVER_ITERATIONS,
                 contact_solver_iterations: int = CONTACT_SOLVER_ITERATIONS,
                 object_poses=None, hand_start: Pose | None = None, engine: str = DEFAULT_ENGINE):
        if not (max_linear_speed > 0 and max_angular_speed > 0):
            raise ValueError('max_linear_speed and max_angular_speed must be > 0')
        if not (leash > 0 and leash_angle > 0 and wrist_force_limit > 0 and wrist_torque_limit > 0):
            raise ValueError('leash, leash_angle, wrist_force_limit and wrist_torque_limit must be > 0')
        self.leash, self.leash_angle = float(leash), float(leash_angle)
        self.wrist_force_limit, self.wrist_torque_limit = float(wrist_force_limit), float(wrist_torque_limit)
        if not (1 <= int(solver_iterations) <= int(contact_solver_iterations)):
            raise ValueError(f'need 1 <= solver_iterations <= contact_solver_iterations, got '
                             f'{solver_iterations}, {contact_solver_iterations}')
        self.solver_iterations = int(solver_iterations)
        self.contact_solver_iterations = int(contact_solver_iterations)
        self.limit_excess_max = 0.0   # rad, the largest joint-limit excess seen (diagnostics)
        self.boosted_steps = 0        # control steps run at contact_solver_iterations
        self.hand_name = hand
        self.scene_name = scene
        self.object_ids = list(objects) if objects else None
        self.object_poses_override = list(object_poses) if object_poses is not None else None
        self.hand_start = hand_start
        self.gui = bool(gui)
        self.workspace = workspace or Workspace()
        self.max_linear_speed = float(max_linear_speed)
        self.max_angular_speed = float(max_angular_speed)
        self.model = load_hand_model(hand_urdf_path(hand))
        self.engine = check_engine(engine)
        if self.gui and engine != 'pybullet':
            raise ValueError(f'gui is pybullet\'s; the {engine} world has none')
        self.world = None
        self.cid = None
        self.emulator = None
        self.scene = None
        self.bodies = None
        self.seed = int(seed)
        self.steps = 0          # control steps since construction (never reset: the clock is monotonic)
        self.build(self.seed)

    # ---- life cycle -----------------------------------------------------------------------------
    def build(self, seed: int) -> None:
        """(Re)create the whole world from scratch: the same seed gives the same world, bit for bit."""
        scene = build_scene(self.scene_name, self.object_ids, seed, self.object_poses_override)
        self.close()
        self.seed = int(seed)
        self.scene = scene
        if self.engine == 'pybullet':
            self.world = make_world('pybullet', gui=self.gui, solver_iterations=self.solver_iterations)
            self.cid = self.world.cid          # pybullet callers (pictures, tests) use the client id
        else:
            self.world = self.cid = make_world(self.engine, sleep=True)   # objects at rest sleep
        self._boost_until = -1
        self.bodies = scene.spawn(self.cid)
        h_start = self.hand_start if self.hand_start is not None else scene.hand_start
        start = Pose.from_matrix(h_start.matrix() @ np.linalg.inv(self.model.T_base_grasp))
        self.start_pose = start
        self.emulator = HandEmulator(self.cid, self.model, start, wrist_speed=self.max_linear_speed,
                                     wrist_angular_speed=self.max_angular_speed,
                                     base_force_limit=self.wrist_force_limit,
                                     base_torque_limit=self.wrist_torque_limit)
        self._twist = None      # (v, w) in the world frame while a twist is active
        self._target = start    # the wrist target that twists integrate
        self._goal = None       # the last wrist pose command (tracked by the emulator)
        self._held = False      # the goal is held back at the leash (the hand is blocked)
        self.body_names = {b: f'fixture:{f.name}' for b, f in zip(self.bodies.fixture_bodies, scene.fixtures)}
        self._fixture_bodies = frozenset(self.bodies.fixture_bodies)
        names = self.emulator.joint_state()[0]
        limited = [(k, self.model.limits[n]) for k, n in enumerate(names) if n not in self.model.actuated]
        self._lim_index = np.array([k for k, _ in limited], dtype=int)
        self._lim_lo = np.array([lim[0] for _, lim in limited])
        self._lim_hi = np.array([lim[1] for _, lim in limited])
        self.body_names.update({b: o.id for b, o in zip(self.bodies.object_bodies, scene.objects)})
        self._step0 = self.steps
        self._built_state = self.world.save_state()   # what restart() returns to

    def reset(self, seed: int | None = None) -> None:
        self.build(self.seed if seed is None else int(seed))

    def restart(self, object_poses, hand_start: Pose) -> None:
        """The world as built, with the objects at object_poses (frames, in the scene's order) and the
        open hand's grasp frame H at hand_start: every restart from the same poses gives the same run,
        whatever ran before (pybullet's restoreState of the state saved at build, the contacts it left
        dropped, the emulator and this world's command state cleared) when the world was built with its
        bodies apart, as rehearse.WorldCache builds it. Cheaper than build() for many runs in one scene
        (rehearsals)."""
        poses = list(object_poses)
        if len(poses) != len(self.bodies.object_bodies):
            raise ValueError(f'restart needs {len(self.bodies.object_bodies)} object poses, got {len(poses)}')
        w = self.world
        w.restore_state(self._built_state)
        w.drop_stale_contacts()   # exact when built with the bodies apart (WorldCache)
        w.set_solver_iterations(self.solver_iterations)
        for body, pose in zip(self.bodies.object_bodies, poses):
            w.reset_body_frame(body, pose)
        start = Pose.from_matrix(hand_start.matrix() @ np.linalg.inv(self.model.T_base_grasp))
        self.start_pose = start
        self.emulator.restart(start)
        self._boost_until = -1
        self._twist, self._target, self._goal, self._held = None, start, None, False
        self._step0 = self.steps
        self.limit_excess_max = 0.0
        self.boosted_steps = 0

    def close(self) -> None:
        if self.emulator is not None:
            self.emulator.close()
            self.emulator = None
        if self.world is not None:
            self.world.close()
            self.world = self.cid = None

    @property
    def control_dt(self) -> float:
        return HandEmulator.control_dt

    @property
    def hand_frame(self) -> str:
        return self.model.base_link

    # ---- commands (already checked) --------------------------------------------------------------
    def command_synergy(self, sigma: float) -> None:
        self.emulator.command_synergy(sigma)

    def command_wrist_pose(self, pose: Pose) -> None:
        """Straight-line servo to pose (minimum-jerk, at the speed limits); cancels a twist."""
        self._twist = None
        self._target = pose
        self._goal, self._held = pose, False
        self.emulator.command_wrist(pose)

    def command_twist(self, linear, angular) -> None:
        """World-frame wrist velocity, integrated into the wrist target every control step until
        stop_twist(); a zero twist holds the current target."""
        v, w = np.asarray(linear, float), np.asarray(angular, float)
        if not (np.any(v) or np.any(w)):
            self.stop_twist()
            return
        if self._twist is None:
            self._target = self.emulator.wrist_target()   # from where the servo is now (mid-path too)
        self._goal, self._held = None, False
        self._twist = (v, w)

    @property
    def twist_active(self) -> bool:
        return self._twist is not None

    def stop_twist(self) -> None:
        if self._twist is not None:
            self._twist = None
            self.emulator.command_wrist(self._target, duration=self.control_dt)

    # ---- stepping -------------------------------------------------------------------------------
    def leashed(self, target: Pose) -> Pose:
        """target pulled back to within leash / leash_angle of the measured palm (itself if inside)."""
        palm = self.emulator.base_pose()
        d = target.position - palm.position
        dist = float(np.linalg.norm(d))
        p = palm.position + d * (self.leash / dist) if dist > self.leash else target.position
        q = target.quaternion
        rel = (Pose((0, 0, 0), q) * Pose((0, 0, 0), palm.quaternion).inverse()).quaternion
        rel = rel if rel[3] >= 0.0 else -rel
        half = math.acos(min(1.0, float(rel[3])))
        if 2.0 * half > self.leash_angle:   # the rotation from the palm, cut to leash_angle
            axis = rel[:3] / np.linalg.norm(rel[:3])
            q = (Pose((0, 0, 0), _rotvec_quat(axis, self.leash_angle)) *
                 Pose((0, 0, 0), palm.quaternion)).quaternion
        if p is target.position and q is target.quaternion:
            return target
        return Pose(p, q)

    @property
    def held(self) -> bool:
        """The wrist target is at the leash: the hand is blocked (pressing with the bounded force)."""
        return self._held

    def step(self) -> None:
        """One control step (10 x 1 ms). Raises SimulationExploded on a blown-up step.

        Twists integrate the target from its leashed value, so a blocked hand's target stays within the
        leash; a pose goal whose tracked target runs past the leash is held there until the palm
        catches up (within half the leash), then tracked again."""
        em, dt = self.emulator, self.control_dt
        if self._twist is not None:
            v, w = self._twist
            base = self.leashed(self._target)
            self._held = base is not self._target
            p = self.workspace.clamp(base.position + v * dt)
            q = Pose((0, 0, 0), _rotvec_quat(w, dt)) * Pose((0, 0, 0), base.quaternion)
            self._target = Pose(p, q.quaternion)
            em.command_wrist(self._target, duration=dt)
        elif self._held and self._goal is not None:
            t = em.wrist_target()
            palm = em.base_pose()
            if float(np.linalg.norm(t.position - palm.position)) < 0.5 * self.leash:
                self._held = False
                em.command_wrist(self._goal)          # unblocked: track the goal again
        em.control_step()
        self._solver_guard()
        if self._twist is None and self._goal is not None and not self._held:
            t = em.wrist_target()
            lt = self.leashed(t)
            if lt is not t:
                self._held = True
                em.command_wrist(lt, duration=dt)
        self.steps += 1
        if (self.steps - self._step0) % 10 == 0:
            self.emulator.check_finite()
            for body in self.bodies.object_bodies:
                try:
                    pose = self.world.body_pose(body)
                except PoseError as e:
                    raise SimulationExploded(f'object {self.body_names[body]!r}: {e}') from None
                if np.any(np.abs(pose.position) > 100.0):
                    raise SimulationExploded(f'object {self.body_names[body]!r} flew to '
                                             f'{np.round(pose.position, 1).tolist()}')

    def _solver_guard(self) -> None:
        """Switch to contact_solver_iterations while the hand touches a fixture or a joint is past its
        limit (and BOOST_HOLD steps after); back to solver_iterations otherwise."""
        em = self.emulator
        q = np.asarray(em.joint_state()[1])[self._lim_index]
        excess = float(max(np.max(self._lim_lo - q), np.max(q - self._lim_hi), 0.0))
        self.limit_excess_max = max(self.limit_excess_max, excess)
        touching = any(c.other_body in self._fixture_bodies for c in em.contacts())
        boosted = self.steps <= self._boost_until
        if touching or excess > LIMIT_TOLERANCE:
            if not boosted:
                self.world.set_solver_iterations(self.contact_solver_iterations)
            self._boost_until = self.steps + BOOST_HOLD
        elif boosted and self.steps == self._boost_until:
            self.world.set_solver_iterations(self.solver_iterations)
        if self.steps <= self._boost_until:
            self.boosted_steps += 1

    # ---- reading --------------------------------------------------------------------------------
    @property
    def sim_time_ns(self) -> int:
        """Sim time as integer nanoseconds: exactly steps x control_dt, monotonic across resets."""
        return self.steps * round(self.control_dt * 1e9)

    def object_poses(self, indices=None) -> list:
        """Every object's frame in the world (the frame of its mesh and of its grasps), not pybullet's
        principal-axes inertial frame; ``indices``: only those objects' (scene order)."""
        bodies = self.bodies.object_bodies
        if indices is not None:
            bodies = [bodies[i] for i in indices]
        return [self.world.body_frame_pose(b) for b in bodies]

    def camera_intrinsics(self, width: int, height: int) -> tuple:
        """(fx, fy, cx, cy) in pixels of render()'s camera."""
        from softhand_sim.engine import render

        return render.intrinsics(width, height)

    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of the scene from a fixed camera behind the start."""
        from softhand_sim.engine import render

        if self.engine != 'pybullet':
            raise NotImplementedError(f'camera pictures are pybullet\'s; none on {self.engine}')
        c = self.scene.hand_start.position
        look = self.scene.regions[next(iter(self.scene.regions))].centre()
        eye = np.array([c[0] - 0.6, c[1] - 0.6, c[2] + 0.5])
        return render.camera_image(self.cid, eye, look, width, height)
