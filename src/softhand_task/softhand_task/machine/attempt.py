"""One attempt of the shelf task: a chosen grasp executed from parking to verifying, or recovering
after a failure (the phases of ShelfTask between two SELECTs). Plain Python, no rclpy."""

from __future__ import annotations

import math

import numpy as np

from softhand_sim.poses import Pose
from softhand_task.machine.motion import palm_down, ramp, translated
from softhand_task.machine.task_types import ObjectRecord, Observation, Result, State

LIFT_TOLERANCE = 0.003   # m a grasp from the front may rise above lip_clear: the shelf profile's planner
                         # clearance (-3 mm) lets the raised hand touch that much

_IN_SHELF = (State.PARKING, State.ALIGNING, State.APPROACHING, State.GRASPING, State.LIFTING)


class Attempt:
    """The grasp being executed (H poses in the world) and its phases: ``step(state, obs)`` runs the
    update of ``state`` (parking .. verifying, recovering) and moves ``machine`` (the ShelfTask: its
    cfg, geometry, approach rule, hand_points, motion, goto) on. ``begin`` starts it parking."""

    def __init__(self, machine, record: ObjectRecord, grasp: Pose, obs: Observation):
        self.machine = machine
        self.cfg, self.geometry, self.motion = machine.cfg, machine.geometry, machine.motion
        self.record = record
        self.object_id = record.object_id
        self.grasp = grasp
        # H poses from the first (outside, or the pre-grasp) to the grasp
        self.approach = machine.approach.path(grasp)
        self.safe = Pose(self.geometry.safe_point(self.approach[0].position), grasp.quaternion)
        # a top grasp slid in under the shelf's top (ApproachRule.slid)
        self.slid = bool(machine.approach.slid(grasp.rotation()[None])[0])
        self.up_max = self._up_max(machine.hand_points)   # m the hand may rise above the grasp
        self.object_start = obs.objects[self.object_id].position.copy()   # for the lift check
        self.releases = 0             # extra release rounds (palm down) for an object clinging to the hand
        self.state: State | None = None
        self._verify_t0 = 0.0         # verifying: sim time it began
        self._rest_since: float | None = None
        self._last_obj_pos: tuple | None = None   # verifying: (sim time, object position)
        self._open_from = 0.0         # recovering: motion-clock time the opening ramp starts
        self._recover_sigma = 0.0     # recovering: synergy the ramp starts from

    def _up_max(self, hand_points) -> float:
        """The lift limit above the grasp. The planner checked the closed hand raised by lip_clear (the
        scene's lift); a grasp rises more only where the whole hand (open or closed) has room under the
        shelf's top; without the hand's points a top grasp rises to palm_back under it, any other only
        lip_clear."""
        ceiling = self.geometry.ceiling
        if ceiling is None:
            return math.inf
        up_max = self.cfg.lip_clear + LIFT_TOLERANCE
        grasp = self.grasp
        if hand_points is not None:
            top = float(np.max(hand_points @ grasp.rotation()[2])) + float(grasp.position[2])
            up_max = max(up_max, ceiling - top - LIFT_TOLERANCE)
        elif self.slid:
            up_max = max(0.0, ceiling - self.cfg.palm_back - float(grasp.position[2]))
        return up_max

    @property
    def pre(self) -> Pose:
        return self.approach[0]

    def begin(self, obs: Observation) -> None:
        self.motion.sigma = self.cfg.sigma_open
        self._goto(State.PARKING, obs, f'{self.object_id}: attempt {self.record.attempts}',
                   [(self.safe, self.cfg.t_park)])

    def step(self, state: State, obs: Observation) -> None:
        self.state = state
        getattr(self, '_do_' + state.value)(obs)

    def _goto(self, state, obs, why, waypoints=None) -> None:
        self.machine.goto(state, obs, why, waypoints)

    def _object_pos(self, obs):
        p = obs.objects.get(self.object_id)
        return None if p is None else p.position

    def _palm(self, obs):
        return obs.palm.position if obs.palm is not None else self.motion.target.position

    # ---- into the shelf and out ---------------------------------------------------------------------
    def _do_parking(self, obs):
        done, reached = self.motion.arrived(obs)
        if done:
            if not reached:
                return self._failed(obs, 'could not reach the safe pose')
            self._goto(State.ALIGNING, obs, 'at the safe pose', [(self.pre, self.cfg.t_align)])

    def _do_aligning(self, obs):
        done, reached = self.motion.arrived(obs)
        if done:
            if not reached:
                return self._failed(obs, 'could not reach the pre-grasp pose')
            # level in to the pre-grasp when it is inside the shelf, then the line to the grasp (a slid
            # top grasp: level in above it, then down the short drop)
            legs = self.approach[1:]
            times = [self.cfg.t_approach] * len(legs)
            if self.slid:
                times[-1] = self.cfg.t_lift
            self._goto(State.APPROACHING, obs, 'aligned', list(zip(legs, times)))

    def _do_approaching(self, obs):
        # blocked short of the grasp: close anyway, the lift check decides
        done, _ = self.motion.arrived(obs)
        if done:
            self._goto(State.GRASPING, obs, 'at the grasp')
            self.motion.path = None

    def _do_grasping(self, obs):
        m = self.motion
        s = min(1.0, m.clock / self.cfg.t_close)
        m.sigma = ramp(self.cfg.sigma_open, self.cfg.sigma_closed, s)
        if m.clock >= self.cfg.t_close + self.cfg.t_hold:
            pos = self._object_pos(obs)
            if pos is not None:
                self.object_start = pos.copy()
            top = translated(m.target, (0.0, 0.0, min(self.cfg.lift, self.up_max)))
            self._goto(State.LIFTING, obs, 'closed', [(top, self.cfg.t_lift)])

    def _holding(self, obs) -> tuple[bool, str]:
        pos = self._object_pos(obs)
        if pos is None:
            return False, 'object vanished from the scene'
        d = float(np.linalg.norm(pos - self._palm(obs)))
        if d > self.cfg.drop_distance:
            return False, f'dropped ({d:.2f} m from the palm)'
        return True, ''

    def _do_lifting(self, obs):
        ok, why = self._holding(obs)
        if not ok:
            return self._failed(obs, why)
        done, _ = self.motion.arrived(obs)
        if not done:
            return
        target = self.motion.target
        rise = float(self._object_pos(obs)[2] - self.object_start[2])
        if rise < self.cfg.lift_check:
            return self._failed(obs, f'not lifted (rose {rise * 100:.1f} cm)')
        hand_up = float(target.position[2] - self.grasp.position[2])
        up_max = min(self.cfg.lift_max, self.up_max)
        if rise < self.cfg.lip_clear and hand_up < up_max - 1e-6:
            # the object sags in the compliant hand: lift on until it clears the lip
            extra = min(self.cfg.lip_clear - rise + 0.005, up_max - hand_up)
            self._goto(State.LIFTING, obs, f'rose {rise * 100:.1f} cm: {extra * 100:.1f} cm more',
                       [(translated(target, (0.0, 0.0, extra)), self.cfg.t_lift)])
            return
        legs = self.machine.approach.retreat(self.grasp, hand_up)
        out = self.geometry.at_level_of(legs[-1].position, self.safe.position)   # level with the safe pose
        legs.append(Pose(out, self.safe.quaternion))
        self._goto(State.WITHDRAWING, obs, f'lifted {rise * 100:.1f} cm',
                   [(p, self.cfg.t_withdraw) for p in legs])

    def _do_withdrawing(self, obs):
        ok, why = self._holding(obs)
        if not ok:
            return self._failed(obs, why)
        done, _ = self.motion.arrived(obs)
        if done:
            drop = Pose(self.geometry.box_drop_point(), self.motion.target.quaternion)
            self._goto(State.MOVING, obs, 'out of the shelf', [(drop, self.cfg.t_move)])

    def _do_moving(self, obs):
        ok, why = self._holding(obs)
        if not ok:
            pos = self._object_pos(obs)
            if pos is not None and self.geometry.in_box(pos, margin=0.05):
                return self._release(obs, f'{why} over the box')
            return self._failed(obs, why)
        done, _ = self.motion.arrived(obs)
        if done:
            self._release(obs, 'over the box')

    # ---- over the box -------------------------------------------------------------------------------
    def _release(self, obs, why, turn_down: bool = False):
        """Open while still, then shake along the horizontal part of the palm normal (away from the
        palm); turn_down: first turn the open hand so that its palm faces the floor, then shake
        sideways."""
        cfg = self.cfg
        here = self.motion.target
        legs = []
        if turn_down:
            here = Pose(here.position, palm_down(here))
            legs.append((here, cfg.t_park))
        z = here.rotation()[:, 2].copy()
        if turn_down:
            z = here.rotation()[:, 0].copy()
        z[2] = 0.0
        n = float(np.linalg.norm(z))
        u = z / n if n > 1e-3 else np.array([1.0, 0.0, 0.0])
        back = translated(here, -cfg.shake_amplitude * u)
        legs.append((here, cfg.t_open))
        for _ in range(cfg.shakes):
            legs += [(back, cfg.t_shake), (here, cfg.t_shake)]
        self._goto(State.RELEASING, obs, why, legs)

    def _do_releasing(self, obs):
        m = self.motion
        s = min(1.0, m.clock / self.cfg.t_open)
        if self.releases == 0:
            m.sigma = ramp(self.cfg.sigma_closed, self.cfg.sigma_open, s)
        done, _ = m.arrived(obs)
        if done:
            m.sigma = self.cfg.sigma_open
            self._last_obj_pos = None
            self._rest_since = None
            self._verify_t0 = obs.t
            self._goto(State.VERIFYING, obs, 'released')

    def _at_rest(self, obs, pos) -> bool:
        """The released object slower than rest_speed for 0.2 s of sim time."""
        last = self._last_obj_pos
        if last is None or obs.t > last[0]:
            if last is not None:
                speed = float(np.linalg.norm(pos - last[1])) / (obs.t - last[0])
                if speed > self.cfg.rest_speed:
                    self._rest_since = None
                elif self._rest_since is None:
                    self._rest_since = last[0]
            self._last_obj_pos = (obs.t, pos.copy())
        return self._rest_since is not None and obs.t - self._rest_since >= 0.2

    def _placed(self, obs, why) -> None:
        self.record.result, self.record.t_end = Result.PLACED, obs.t
        self._goto(State.SELECT, obs, why)

    def _do_verifying(self, obs):
        pos = self._object_pos(obs)
        if pos is not None and self._at_rest(obs, pos) and self.geometry.in_box(pos):
            return self._placed(obs, f'{self.object_id} in the box')
        if obs.t - self._verify_t0 < self.cfg.verify_timeout:
            return
        if pos is not None and self.geometry.in_box(pos):
            return self._placed(obs, f'{self.object_id} in the box (still moving)')
        if (pos is not None and self.releases < self.cfg.release_rounds
                and float(np.linalg.norm(pos - self._palm(obs))) < self.cfg.cling_distance):
            self.releases += 1
            return self._release(obs, f'{self.object_id} clings to the open hand: palm down, shake again',
                                 turn_down=True)
        where = 'not in the scene' if pos is None else f'at ({pos[0]:.2f}, {pos[1]:.2f}, {pos[2]:.2f})'
        self._failed(obs, f'not in the box after release: {where}')

    # ---- after a failure ----------------------------------------------------------------------------
    def _failed(self, obs, why):
        """Open and get out without driving into the shelf again.

        In the shelf (up to lifting) a raised hand first goes back down to the grasp height, so the
        object is set down instead of dropped and the opening fingers stay clear of the shelf top; then
        back along the approach line to the pre-grasp and out to the safe pose. Once withdrawing (the
        hand is on its way out), straight on out: going back to the pre-grasp would push the hand into
        the shelf and onto the dropped object. The hand opens on a ramp (t_open), never in one step."""
        cfg, m = self.cfg, self.motion
        self.record.failures.append(why)
        here = m.target
        waypoints = []
        if self.state in (State.GRASPING, State.LIFTING):
            if float(np.linalg.norm(here.position - self.grasp.position)) > 1e-3:
                waypoints.append((self.grasp, cfg.t_lift))
            here = self.grasp
        open_leg = len(waypoints)
        waypoints.append((here, cfg.t_open))   # opening: the ramp runs on this leg
        if not self.geometry.is_safe(here.position, 1e-3):
            if self.state in _IN_SHELF:
                # back through the approach's poses (a slid grasp: up, then level out under the top)
                dz = 0.0 if self.slid else max(0.0, float(here.position[2] - self.grasp.position[2]))
                waypoints += [(translated(p, (0.0, 0.0, dz)), cfg.t_withdraw)
                              for p in reversed(self.approach[:-1])]
                waypoints.append((translated(self.safe, (0.0, 0.0, dz)), cfg.t_withdraw))
            else:
                waypoints.append((Pose(self.geometry.safe_point(here.position), here.quaternion),
                                  cfg.t_withdraw))
        self._recover_sigma = m.sigma if m.sigma is not None else cfg.sigma_closed
        self._goto(State.RECOVERING, obs, f'{self.object_id}: {why}', waypoints)
        self._open_from = m.opening_from(open_leg)

    def _do_recovering(self, obs):
        m = self.motion
        s = min(1.0, max(0.0, (m.clock - self._open_from) / self.cfg.t_open))
        m.sigma = ramp(self._recover_sigma, self.cfg.sigma_open, s)
        done, _ = m.arrived(obs)
        if done:
            rec, geo = self.record, self.geometry
            pos = self._object_pos(obs)
            if pos is not None and geo.in_box(pos):
                rec.result, rec.t_end = Result.PLACED, obs.t
            elif rec.attempts >= self.cfg.max_attempts or pos is None or not geo.in_pick(pos):
                rec.t_end = obs.t
                rec.result = Result.GAVE_UP if pos is not None and geo.in_pick(pos) else Result.LOST
            self._goto(State.SELECT, obs, 'recovered')

