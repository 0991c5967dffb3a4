"""The simulation loop behind sim_node, without ROS: a thread that steps a SimWorld, paced to the wall
clock (``RealTime``) or one step per controller answer (``LockStep``).

Every control step the loop applies the commands waiting in its ``CommandInbox`` in order (each
checked, clamped or rejected, counted; the newest stands), steps the world and has its face publish
the state. Reset and step requests are queued and answered by the loop thread itself (the caller
waits, bounded), so they never race the physics. A blown-up step resets the world and is reported.
The loop talks to its ROS face through ``LoopFace`` (commands in, state and log lines out) and
reports a plain ``LoopStatus``.
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from softhand_sim.emulator.sim_world import (
    CommandError,
    SimulationExploded,
    SimWorld,
    check_pose,
    check_synergy,
    check_twist,
)

SERVICE_TIMEOUT = 30.0   # s a request waits for the simulation loop
COMMAND_POLL = 0.001     # s between command polls while the paced loop waits
LOCKSTEP_REPUBLISH = 0.5  # s of wall time between repeats of the state a lock-step loop waits on
LOCKSTEP_FAST_POLL = 0.0002   # s between polls for the answer in the first LOCKSTEP_FAST_POLL_FOR s
LOCKSTEP_FAST_POLL_FOR = 0.05
WARN_EVERY = 2.0         # s between warnings of one kind of problem
ERROR_SHOWN_FOR = 5.0    # s the diagnostics report an explosion


class PoseCommand(NamedTuple):
    position: tuple
    quaternion: tuple      # x, y, z, w
    frame: str


class TwistCommand(NamedTuple):
    linear: tuple
    angular: tuple
    frame: str


class StepCommand(NamedTuple):
    """A lock-step answer: to the state stamped ``stamp`` ns, with an optional synergy and wrist pose
    ((position, quaternion) in ``frame``); ``error`` names why a command could not be read."""
    stamp: int = 0
    synergy: float | None = None
    wrist: tuple | None = None
    frame: str = ''
    error: str = ''


class CommandInbox:
    """The commands that arrived since the loop last took them, oldest first, as plain values (the face
    fills it from the loop thread). Every one is checked and counted when the loop applies them, so
    the diagnostics count what arrived; the newest of each kind is the one that stands."""

    def __init__(self):
        self.synergy: list = []
        self.wrist_pose: list = []   # PoseCommand
        self.twist: list = []        # TwistCommand
        self.twist_wall = 0.0        # monotonic time of the last twist (a quiet teleop stops the twist)
        self.step: StepCommand | None = None

    def put_synergy(self, sigma) -> None:
        self.synergy.append(sigma)

    def put_wrist_pose(self, pose: PoseCommand) -> None:
        self.wrist_pose.append(pose)

    def put_twist(self, twist: TwistCommand) -> None:
        self.twist.append(twist)
        self.twist_wall = time.monotonic()

    def pending(self) -> bool:
        """A synergy, wrist pose or twist command waits."""
        return bool(self.synergy or self.wrist_pose or self.twist)

    def take(self) -> tuple:
        """(synergies, wrist poses, twists) waiting, the inbox emptied of them."""
        out = (self.synergy, self.wrist_pose, self.twist)
        self.synergy, self.wrist_pose, self.twist = [], [], []
        return out

    def clear(self) -> None:
        self.take()
        self.step = None


@dataclass
class LoopStatus:
    """What the diagnostics say: level 'ok' | 'warn' | 'error', a message, and key -> text values."""
    level: str
    message: str
    values: dict


class LoopFace(Protocol):
    """The loop's ROS face: fills the inbox, publishes, logs. Called from the loop thread only."""

    def take_commands(self) -> bool:
        """Move waiting synergy, wrist pose and twist commands into the inbox; True if any arrived."""

    def take_step_command(self) -> None:
        """Move the newest waiting step command into the inbox."""

    def publish_step(self, full: bool = False) -> None:
        """The state after a control step (``full``: with the scene, for a lock-step repeat)."""

    def publish_scene(self) -> None: ...

    def publish_camera(self) -> None: ...

    def publish_diagnostics(self, status: LoopStatus) -> None: ...

    def warn(self, text: str) -> None: ...

    def error(self, text: str) -> None: ...

    def ok(self) -> bool:
        """False once the face has shut down: the loop then ends without a word."""


class RealTime:
    """Pacing to real_time_factor x the wall clock (0: as fast as possible). Steps are due on a
    schedule from an anchor (wall time, step); a loop more than 0.2 s behind keeps the pace from
    where it is instead of catching up."""

    lockstep = False

    def __init__(self):
        self._anchor = None

    def resync(self) -> None:
        """The schedule starts again from the next step (a new factor, a pause, a request)."""
        self._anchor = None

    def state_changed(self) -> None:
        pass

    def iteration(self, loop: SimLoop) -> None:
        dt = loop.world.control_dt
        loop.one_step()
        now = time.monotonic()
        loop.housekeeping(now)
        rtf = loop.real_time_factor
        if rtf > 0.0:
            anchor = self._anchor
            if anchor is None:
                anchor = self._anchor = (now, loop.world.steps)
            due = anchor[0] + (loop.world.steps - anchor[1]) * dt / rtf
            if due > now:
                self._pace(loop, due, dt / rtf)
            elif now - due > 0.2:   # too far behind to catch up: keep the pace from here
                self._anchor = (now, loop.world.steps)

    @staticmethod
    def _pace(loop: SimLoop, due: float, lead: float) -> None:
        """Sleep until the next step is due, polling the commands every millisecond: a command that
        arrives starts the step at once if that is at most one step ahead of the schedule (so the
        command-to-state latency is about one step's compute, not up to two steps, and the pace over
        time is unchanged)."""
        while not loop.stopped:
            now = time.monotonic()
            if now >= due:
                return
            pending = loop.inbox.pending() or loop.face.take_commands()
            if pending and now >= due - lead:
                return
            loop.wait(min(COMMAND_POLL, due - now))


class LockStep:
    """One controller drives the clock: a step per step command answering the state stamped with the
    current sim time. While it waits the loop publishes that state again every LOCKSTEP_REPUBLISH s
    of wall time (for a late controller) and polls fast for an answer just after a publication, slowly
    after. An answer to an older state (a repeat's duplicate) is dropped; one to a later state answers
    nothing and is rejected."""

    lockstep = True

    def __init__(self):
        self._published = 0.0   # wall time the state was last published (0: publish it now)

    def resync(self) -> None:
        pass

    def state_changed(self) -> None:
        """A rebuilt world: its state is published at once."""
        self._published = 0.0

    def iteration(self, loop: SimLoop) -> None:
        now = time.monotonic()
        answer = self._answer(loop)
        if answer is None:
            if loop.diagnostics_due(now):
                loop.publish_diagnostics()
            if now - self._published >= LOCKSTEP_REPUBLISH:
                loop.face.publish_step(full=True)
                self._published = now
            # an answer is due within milliseconds of the state: poll fast then, slowly after
            fresh = now - self._published < LOCKSTEP_FAST_POLL_FOR
            loop.wait(LOCKSTEP_FAST_POLL if fresh else COMMAND_POLL)
            return
        loop.apply_step_command(answer)
        loop.one_step()
        self._published = time.monotonic()
        loop.housekeeping(now)

    @staticmethod
    def _answer(loop: SimLoop) -> StepCommand | None:
        """The waiting step command if it answers the current state, else None (counted and warned
        when it cannot be read or answers a later state)."""
        loop.face.take_step_command()
        cmd, loop.inbox.step = loop.inbox.step, None
        if cmd is None:
            return None
        if cmd.error:
            loop.reject('step_command', 'step_command', cmd.error)
            return None
        now = loop.world.sim_time_ns
        if cmd.stamp != now:
            if cmd.stamp > now:
                loop.reject('step_command', 'step_command stamp',
                            f'step_command stamped {cmd.stamp * 1e-9:.3f} s answers no state '
                            f'(sim time {now * 1e-9:.3f} s): ignored')
            return None
        return cmd


class SimLoop:
    """The thread that runs a SimWorld for its face.

    world: the SimWorld (owned: closed with the loop); face: a LoopFace; pacing: RealTime() or
    LockStep(); real_time_factor: the target (RealTime's pace; reported in either); seed: what a reset
    request builds with; twist_timeout: a twist stops after this long without a new one (s, wall);
    diagnostics_period, camera_period: s of wall time between diagnostics and camera images (0: none).
    """

    def __init__(self, world: SimWorld, face: LoopFace, pacing: RealTime | LockStep, *,
                 real_time_factor: float = 1.0, seed: int | None = None, twist_timeout: float = 0.5,
                 diagnostics_period: float = 1.0, camera_period: float = 0.0):
        self.world = world
        self.face = face
        self.pacing = pacing
        self.inbox = CommandInbox()
        self._rtf = float(real_time_factor)
        self.seed = world.seed if seed is None else int(seed)
        self.twist_timeout = float(twist_timeout)
        self._diag_period = float(diagnostics_period)
        self._camera_period = float(camera_period)
        self.paused = False
        self.explosions = 0
        self.last_explosion = ''
        self.rejected = collections.Counter()
        self.clamped = collections.Counter()
        self._last_warn = {}
        self._requests: queue.Queue = queue.Queue()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._step_times = collections.deque(maxlen=200)
        self._diag_mark = (time.monotonic(), world.steps)
        self._next_diag = time.monotonic()
        self._next_camera = time.monotonic()
        self._rtf_achieved = 0.0
        self._error_until = 0.0
        self._thread = threading.Thread(target=self._run, name='sim_loop', daemon=True)

    # ---- life cycle and requests (any thread) ----------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.world.close()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``, less when the loop is stopped (then True)."""
        return self._stop.wait(seconds)

    @property
    def real_time_factor(self) -> float:
        return self._rtf

    @real_time_factor.setter
    def real_time_factor(self, value: float) -> None:
        self._rtf = float(value)
        self.pacing.resync()

    def sim_time(self) -> float:
        return self.world.sim_time_ns * 1e-9

    def set_paused(self, paused: bool) -> str:
        """Pause or run (diagnostics go on while paused); the answer for the caller."""
        was = self.paused
        self.paused = bool(paused)
        self.pacing.resync()
        self._wake.set()
        state = 'paused' if self.paused else 'running'
        return f'{"already " if was == self.paused else ""}{state} at t = {self.sim_time():.3f} s'

    def reset(self) -> tuple:
        """(ok, message): the world rebuilt with ``seed``, by the loop thread."""
        return self._request('reset')

    def step(self) -> tuple:
        """(ok, message): one control step while paused, by the loop thread."""
        if not self.paused:
            return False, 'step works only while paused (call pause first)'
        return self._request('step')

    def _request(self, kind: str) -> tuple:
        done = threading.Event()
        box = {}
        self._requests.put((kind, done, box))
        self._wake.set()
        if not done.wait(SERVICE_TIMEOUT):
            return False, f'{kind}: the simulation loop did not answer within {SERVICE_TIMEOUT:g} s'
        return box['ok'], box['message']

    # ---- the loop thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        """Run the pacing's iterations until stopped; an error is warned (throttled) and the loop goes
        on, so no bad input or failed publish stops the simulation."""
        while not self._stop.is_set():
            try:
                self._serve()
                if self.paused:   # diagnostics go on (they say it is paused)
                    if self.diagnostics_due(time.monotonic()):
                        self.publish_diagnostics()
                    self._wake.wait(0.05)
                    self._wake.clear()
                    continue
                self.pacing.iteration(self)
            except Exception as e:  # noqa: BLE001 - keep simulating; the message names the problem
                if not self.face.ok() or self._stop.is_set():
                    return
                self.throttled('loop', f'simulation loop error: {type(e).__name__}: {e}')
                self._stop.wait(0.01)

    def _serve(self) -> None:
        """Answer the queued requests."""
        while True:
            try:
                kind, done, box = self._requests.get_nowait()
            except queue.Empty:
                return
            try:
                if kind == 'reset':
                    self.world.reset(self.seed)
                    self.inbox.clear()
                    self.face.publish_scene()
                    self.pacing.state_changed()
                    box['ok'] = True
                    box['message'] = (f'reset: {self.world.scene_name} scene, seed {self.seed}, '
                                      f't = {self.sim_time():.3f} s')
                elif kind == 'step':
                    self.one_step()
                    box['ok'], box['message'] = True, f'stepped to t = {self.sim_time():.3f} s'
            except Exception as e:  # noqa: BLE001 - a failed request must answer, not kill the loop
                box['ok'], box['message'] = False, f'{kind} failed: {e}'
            finally:
                self.pacing.resync()
                done.set()

    def one_step(self) -> None:
        """The waiting commands applied, one control step, its state published (a blown-up step:
        the world reset instead)."""
        self._apply_commands()
        t0 = time.perf_counter()
        try:
            self.world.step()
        except SimulationExploded as e:
            self._exploded(e)
            return
        self._step_times.append(time.perf_counter() - t0)
        self.face.publish_step()

    def _exploded(self, e: Exception) -> None:
        self.explosions += 1
        self.last_explosion = f't = {self.sim_time():.3f} s: {e}'
        self.face.error(f'simulation exploded ({self.last_explosion}); resetting the world '
                        f'with seed {self.world.seed}')
        self._error_until = time.monotonic() + ERROR_SHOWN_FOR
        try:
            self.world.reset(self.world.seed)
        except Exception as e2:  # noqa: BLE001
            self.face.error(f'reset after the explosion failed: {e2}')
        self.face.publish_scene()
        self.publish_diagnostics()
        self.pacing.state_changed()

    def housekeeping(self, now: float) -> None:
        """Diagnostics and camera images when due (wall-time rates)."""
        if self.diagnostics_due(now):
            self.publish_diagnostics()
        if self._camera_period and now >= self._next_camera:
            self._next_camera = now + self._camera_period
            self.face.publish_camera()

    # ---- commands -------------------------------------------------------------------------------
    def throttled(self, key: str, text: str) -> None:
        """A warning at most every WARN_EVERY s per kind of problem, so every problem is named."""
        now = time.monotonic()
        if now - self._last_warn.get(key, -1e9) >= WARN_EVERY:
            self._last_warn[key] = now
            self.face.warn(text)

    def reject(self, source: str, key: str, text: str) -> None:
        """A command from ``source`` that cannot be used: counted and warned."""
        self.rejected[source] += 1
        self.throttled(key, text)

    def _clamped(self, kind: str, warnings, key=None) -> None:
        for text in warnings:
            self.clamped[kind] += 1
            self.throttled(key or text[:40], text)

    def apply_step_command(self, cmd: StepCommand) -> None:
        """A lock-step answer's synergy and wrist pose, checked and counted as the topics' commands."""
        w = self.world
        if cmd.synergy is not None:
            sigma = self._newest_valid([cmd.synergy], check_synergy, 'synergy', 'step_command', 'synergy',
                                       'synergy range')
            if sigma is not None:
                w.command_synergy(sigma)
        if cmd.wrist is not None:
            pose = self._newest_valid([cmd.wrist], lambda c: check_pose(c[0], c[1], cmd.frame, w.workspace),
                                      'wrist_pose', 'step_command')
            if pose is not None:
                w.command_wrist_pose(pose)

    def _apply_commands(self) -> None:
        """The inbox's commands, in the order synergy, wrist pose, twist (a pose cancels a twist)."""
        box, w = self.inbox, self.world
        self.face.take_commands()
        synergies, poses, twists = box.take()
        # every command is checked and counted; only the newest valid one of each kind reaches the world
        # (the ones before it would be overwritten within this step: a flood costs checks, not physics)
        sigma = self._newest_valid(synergies, check_synergy, 'synergy', 'synergy', 'synergy', 'synergy range')
        if sigma is not None:
            w.command_synergy(sigma)
        pose = self._newest_valid(poses, lambda c: check_pose(c.position, c.quaternion, c.frame, w.workspace),
                                  'wrist_pose', 'wrist_pose')
        if pose is not None:
            w.command_wrist_pose(pose)
            twists = []                # a wrist pose cancels the twists that came with it
        twist = self._newest_valid(twists, lambda c: check_twist(
            c.linear, c.angular, c.frame, w.hand_frame, w.emulator.base_pose(), w.max_linear_speed,
            w.max_angular_speed), 'wrist_twist', 'wrist_twist')
        if twist is not None:
            w.command_twist(*twist)
        elif not twists and w.twist_active and time.monotonic() - box.twist_wall > self.twist_timeout:
            w.stop_twist()   # the teleop went quiet: hold the hand where it is

    def _newest_valid(self, commands, check, kind: str, source: str, reject_key: str | None = None,
                      clamp_key: str | None = None):
        """The checked value of the newest command that passes check(command) -> (value..., warnings),
        or None; each one is checked, its clamps and rejections counted and warned (throttled by key,
        or by the text's start)."""
        newest = None
        for c in commands:
            try:
                *value, warns = check(c)
            except CommandError as e:
                self.reject(source, reject_key or str(e)[:40], str(e))
                continue
            self._clamped(kind, warns, clamp_key)
            newest = value[0] if len(value) == 1 else tuple(value)
        return newest

    # ---- diagnostics ----------------------------------------------------------------------------
    def diagnostics_due(self, now: float) -> bool:
        return now >= self._next_diag

    def publish_diagnostics(self) -> None:
        self.face.publish_diagnostics(self.status())

    def status(self) -> LoopStatus:
        """The loop's state for the diagnostics; the achieved real-time factor is measured since the
        previous call."""
        now = time.monotonic()
        w = self.world
        self._next_diag = now + self._diag_period
        t0, s0 = self._diag_mark
        steps = w.steps - s0
        if now > t0 and steps >= 0:
            self._rtf_achieved = steps * w.control_dt / (now - t0)
        self._diag_mark = (now, w.steps)
        times = list(self._step_times)
        mean_ms = 1e3 * sum(times) / len(times) if times else 0.0
        max_ms = 1e3 * max(times) if times else 0.0
        rtf, lockstep = self._rtf, self.pacing.lockstep
        if now < self._error_until:
            level, message = 'error', f'exploded and reset: {self.last_explosion}'
        elif self.paused:
            level, message = 'ok', 'paused'
        elif lockstep:
            level, message = 'ok', 'lock-step'
        elif rtf > 0 and self._rtf_achieved < 0.9 * rtf:
            level, message = 'warn', f'real-time factor {self._rtf_achieved:.2f} below the target {rtf:g}'
        else:
            level, message = 'ok', 'running'
        values = {'real_time_factor_target': f'{rtf:g}', 'real_time_factor': f'{self._rtf_achieved:.4f}',
                  'step_time_ms': f'{mean_ms:.3f}', 'step_time_max_ms': f'{max_ms:.3f}',
                  'sim_time': f'{self.sim_time():.3f}', 'steps': str(w.steps),
                  'paused': str(self.paused).lower(), 'lockstep': str(lockstep).lower(),
                  'explosions': str(self.explosions), 'last_explosion': self.last_explosion,
                  'scene': w.scene_name, 'seed': str(w.seed),
                  'rejected_commands': str(sum(self.rejected.values())),
                  'clamped_commands': str(sum(self.clamped.values())),
                  'wrist_held': str(w.held).lower(),
                  'joint_limit_excess_max_rad': f'{w.limit_excess_max:.4f}',
                  'contact_solver_steps': str(w.boosted_steps)}
        return LoopStatus(level, message, values)
