"""Teleoperation mappings, pure Python: keys and sensor_msgs/Joy arrays -> wrist twist and synergy.

The keyboard follows teleop_twist_keyboard's conventions (u i o / j k l / m , . move and turn, shift for
holonomic strafing, t/b up/down, q/z w/x e/c scale the speeds, any other key stops), extended to the six
degrees of freedom of a free-floating hand and to the synergy:
  a/d  roll (+/- about x)      r/f  pitch (+/- about y)
  g/h  close/open the synergy by one step     G/H  close/open fully
The Joy mapping takes axis and button indices from parameters, so any joystick driver works.
No rclpy: the nodes (teleop_keyboard, teleop_joy) only carry these commands over ROS.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

# key -> (x, y, z, roll, pitch, yaw) unit directions; x, y, z, yaw as teleop_twist_keyboard
MOVE_BINDINGS = {
    'i': (1, 0, 0, 0, 0, 0), 'o': (1, 0, 0, 0, 0, -1), 'j': (0, 0, 0, 0, 0, 1), 'l': (0, 0, 0, 0, 0, -1),
    'u': (1, 0, 0, 0, 0, 1), ',': (-1, 0, 0, 0, 0, 0), '.': (-1, 0, 0, 0, 0, 1), 'm': (-1, 0, 0, 0, 0, -1),
    'O': (1, -1, 0, 0, 0, 0), 'I': (1, 0, 0, 0, 0, 0), 'J': (0, 1, 0, 0, 0, 0), 'L': (0, -1, 0, 0, 0, 0),
    'U': (1, 1, 0, 0, 0, 0), '<': (-1, 0, 0, 0, 0, 0), '>': (-1, -1, 0, 0, 0, 0), 'M': (-1, 1, 0, 0, 0, 0),
    't': (0, 0, 1, 0, 0, 0), 'b': (0, 0, -1, 0, 0, 0),
    'a': (0, 0, 0, 1, 0, 0), 'd': (0, 0, 0, -1, 0, 0), 'r': (0, 0, 0, 0, 1, 0), 'f': (0, 0, 0, 0, -1, 0),
}
# key -> (linear speed factor, angular speed factor)
SPEED_BINDINGS = {'q': (1.1, 1.1), 'z': (0.9, 0.9), 'w': (1.1, 1.0), 'x': (0.9, 1.0), 'e': (1.0, 1.1),
                  'c': (1.0, 0.9)}
# key -> synergy change (+ closes); 'G'/'H' go to the limit
SYNERGY_BINDINGS = {'g': 1.0, 'h': -1.0, 'G': math.inf, 'H': -math.inf}

HELP = """
softhand keyboard teleoperation (teleop_twist_keyboard layout, plus roll/pitch and the synergy)
---------------------------------------------------------------------------------------------
Moving around:        u    i    o          holonomic (shift):  U    I    O
                      j    k    l                              J    K    L
                      m    ,    .                              M    <    >
t / b : up / down      a / d : roll +/-     r / f : pitch +/-
g / h : close / open the hand by one step   G / H : close / open fully
q / z : all speeds x1.1 / x0.9   w / x : linear only   e / c : angular only
anything else : stop              CTRL-C : quit
"""


@dataclass(frozen=True)
class TeleopCommand:
    """What a teleop input asks for: a wrist twist (m/s, rad/s) and, when it changed, the synergy
    (0 open .. 1 closed; None = leave the synergy command as it is)."""

    linear: tuple = (0.0, 0.0, 0.0)
    angular: tuple = (0.0, 0.0, 0.0)
    synergy: float | None = None

    @property
    def is_zero_twist(self) -> bool:
        return not any(self.linear) and not any(self.angular)


def _clamp01(x: float) -> float:
    return min(1.0, max(0.0, x))


class KeyboardTeleop:
    """Key presses -> TeleopCommand, with teleop_twist_keyboard's speed scaling.

    speed (m/s) and turn (rad/s) are the current linear and angular speeds; scaling keys change them
    within [min_*, max_*] (a documented clamp). synergy_step is the change per g/h press.
    """

    def __init__(self, speed: float = 0.1, turn: float = 0.5, synergy_step: float = 0.1,
                 max_speed: float = 1.0, max_turn: float = 3.0, min_speed: float = 0.005,
                 min_turn: float = 0.02):
        for name, v in (('speed', speed), ('turn', turn), ('synergy_step', synergy_step)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f'{name} must be a positive finite number, got {v!r}')
        self.min_speed, self.max_speed = min_speed, max_speed
        self.min_turn, self.max_turn = min_turn, max_turn
        self.speed = min(max(speed, min_speed), max_speed)
        self.turn = min(max(turn, min_turn), max_turn)
        self.synergy_step = synergy_step
        self.synergy = 0.0
        self._direction = (0, 0, 0, 0, 0, 0)

    def set_synergy(self, sigma: float) -> None:
        """Follow the synergy the hand really has (e.g. after a reset), clamped to [0, 1]."""
        if math.isfinite(sigma):
            self.synergy = _clamp01(sigma)

    def press(self, key: str) -> TeleopCommand:
        """The command after one key press; '' (no key within the timeout) stops like any other key."""
        synergy = None
        if key in MOVE_BINDINGS:
            self._direction = MOVE_BINDINGS[key]
        elif key in SPEED_BINDINGS:
            fl, fa = SPEED_BINDINGS[key]
            self.speed = min(max(self.speed * fl, self.min_speed), self.max_speed)
            self.turn = min(max(self.turn * fa, self.min_turn), self.max_turn)
        elif key in SYNERGY_BINDINGS:
            delta = SYNERGY_BINDINGS[key]
            step = delta * self.synergy_step if math.isfinite(delta) else delta
            self.synergy = _clamp01(self.synergy + step)
            synergy = self.synergy
            self._direction = (0, 0, 0, 0, 0, 0)
        else:
            self._direction = (0, 0, 0, 0, 0, 0)
        return self.command(synergy)

    def command(self, synergy: float | None = None) -> TeleopCommand:
        d = self._direction
        return TeleopCommand(tuple(float(v * self.speed) for v in d[:3]),
                             tuple(float(v * self.turn) for v in d[3:]), synergy)

    def status(self) -> str:
        return f'speed {self.speed:.3f} m/s  turn {self.turn:.3f} rad/s  synergy {self.synergy:.2f}'


@dataclass(frozen=True)
class JoyConfig:
    """Which Joy axes and buttons do what. An index of -1 means unused.

    axes: indices for (linear x, y, z, angular x, y, z); scales: the twist per unit axis value
    (m/s or rad/s; a negative scale flips an axis). deadzone: |axis| below it reads 0. enable_button:
    a dead-man button that must be held for any motion (-1 = always enabled). close_button /
    open_button integrate the synergy at synergy_rate (1/s) while held. synergy_axis: an analogue
    trigger mapped to the synergy directly, rest value synergy_axis_rest (usually +1) = open and
    the other end = closed.
    """

    axes: tuple = (1, 0, 4, -1, -1, 3)
    scales: tuple = (0.2, 0.2, 0.2, 1.0, 1.0, 1.0)
    deadzone: float = 0.05
    enable_button: int = -1
    close_button: int = 0
    open_button: int = 1
    synergy_rate: float = 1.0
    synergy_axis: int = -1
    synergy_axis_rest: float = 1.0

    def __post_init__(self):
        if len(self.axes) != 6 or len(self.scales) != 6:
            raise ValueError(f'axes and scales need 6 entries (linear x y z, angular x y z), got '
                             f'{len(self.axes)} and {len(self.scales)}')
        if any(int(a) != a or a < -1 for a in self.axes):
            raise ValueError(f'axis indices must be integers >= -1, got {list(self.axes)}')
        if not all(math.isfinite(s) for s in self.scales):
            raise ValueError(f'scales must be finite, got {list(self.scales)}')
        if not (0.0 <= self.deadzone < 1.0):
            raise ValueError(f'deadzone must be in [0, 1), got {self.deadzone}')
        if not (math.isfinite(self.synergy_rate) and self.synergy_rate > 0.0):
            raise ValueError(f'synergy_rate must be positive, got {self.synergy_rate}')
        if self.synergy_axis_rest not in (-1.0, 1.0):
            raise ValueError(f'synergy_axis_rest must be -1 or 1, got {self.synergy_axis_rest}')


# teleop_twist_joy's parameter names for the six twist components, in JoyConfig.axes order, and its
# default scales (0.5 on linear x and yaw)
TWIST_JOY_COMPONENTS = (('linear', 'x'), ('linear', 'y'), ('linear', 'z'),
                        ('angular', 'roll'), ('angular', 'pitch'), ('angular', 'yaw'))
TWIST_JOY_DEFAULT_SCALES = (0.5, 0.0, 0.0, 0.0, 0.0, 0.5)
NOT_GIVEN = -2   # an axis_linear.* / axis_angular.* index left unset: the node's own axes decide


def with_twist_joy_names(config: JoyConfig, values: dict, require_enable_button: bool = True) -> JoyConfig:
    """config with teleop_twist_joy's parameters applied, so its YAML files drive this mapping too.

    values: 'axis_linear.x' .. 'axis_angular.yaw' -> index (NOT_GIVEN or absent: keep config's) and
    'scale_linear.x' .. -> scale, a scale applied only with its axis (teleop_twist_joy pairs them).
    require_enable_button False: no dead-man button whatever enable_button says."""
    axes, scales = list(config.axes), list(config.scales)
    for k, (kind, comp) in enumerate(TWIST_JOY_COMPONENTS):
        index = int(values.get(f'axis_{kind}.{comp}', NOT_GIVEN))
        if index == NOT_GIVEN:
            continue
        axes[k] = index
        scales[k] = float(values.get(f'scale_{kind}.{comp}', TWIST_JOY_DEFAULT_SCALES[k]))
    enable = config.enable_button if require_enable_button else -1
    return dataclasses.replace(config, axes=tuple(axes), scales=tuple(scales), enable_button=enable)


class JoyTeleop:
    """sensor_msgs/Joy arrays -> TeleopCommand. ``problems`` lists what was wrong with the last
    message (an index beyond the arrays, a non-finite axis: read as 0) for a throttled warning."""

    def __init__(self, config: JoyConfig | None = None):
        self.config = config or JoyConfig()
        self.synergy = 0.0
        self.problems: list = []

    def _axis(self, axes, index: int) -> float:
        if index < 0:
            return 0.0
        if index >= len(axes):
            self.problems.append(f'axis {index} missing (the Joy message has {len(axes)} axes)')
            return 0.0
        v = float(axes[index])
        if not math.isfinite(v):
            self.problems.append(f'axis {index} is {v}')
            return 0.0
        v = max(-1.0, min(1.0, v))
        return 0.0 if abs(v) < self.config.deadzone else v

    def _button(self, buttons, index: int) -> bool:
        if index < 0:
            return False
        if index >= len(buttons):
            self.problems.append(f'button {index} missing (the Joy message has {len(buttons)} buttons)')
            return False
        return bool(buttons[index])

    def update(self, axes, buttons, dt: float) -> TeleopCommand:
        """The command for one Joy message; dt (s) since the previous one, for the synergy buttons."""
        self.problems = []
        c = self.config
        dt = dt if math.isfinite(dt) and dt > 0.0 else 0.0
        dt = min(dt, 0.2)  # a long gap between messages must not jump the synergy
        enabled = c.enable_button < 0 or self._button(buttons, c.enable_button)
        values = [self._axis(axes, a) * s if enabled else 0.0 for a, s in zip(c.axes, c.scales)]
        synergy = None
        if c.synergy_axis >= len(axes):
            self.problems.append(f'synergy axis {c.synergy_axis} missing '
                                 f'(the Joy message has {len(axes)} axes)')
        elif c.synergy_axis >= 0:
            raw = float(axes[c.synergy_axis])
            if not math.isfinite(raw):
                self.problems.append(f'synergy axis {c.synergy_axis} is {raw}')
                raw = c.synergy_axis_rest
            # rest end = 0 (open), the other end = 1 (closed)
            sigma = _clamp01(0.5 * (1.0 - c.synergy_axis_rest * max(-1.0, min(1.0, raw))))
            if sigma != self.synergy:
                self.synergy = synergy = sigma
        close = self._button(buttons, c.close_button)
        open_ = self._button(buttons, c.open_button)
        if close != open_:
            new = _clamp01(self.synergy + (1.0 if close else -1.0) * c.synergy_rate * dt)
            if new != self.synergy:
                self.synergy = synergy = new
        return TeleopCommand(tuple(values[:3]), tuple(values[3:]), synergy)
