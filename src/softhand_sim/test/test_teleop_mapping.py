"""Keyboard and Joy mappings: teleop_twist_keyboard conventions, synergy keys, configurable Joy axes."""

import math

import pytest

from softhand_sim.teleop.mapping import JoyConfig, JoyTeleop, KeyboardTeleop


def test_keyboard_moves_like_teleop_twist_keyboard():
    k = KeyboardTeleop(speed=0.1, turn=0.5)
    c = k.press('i')
    assert c.linear == (0.1, 0.0, 0.0) and c.angular == (0.0, 0.0, 0.0) and c.synergy is None
    assert k.press(',').linear == (-0.1, 0.0, 0.0)
    c = k.press('u')  # forward and turn left
    assert c.linear == (0.1, 0.0, 0.0) and c.angular == (0.0, 0.0, 0.5)
    assert k.press('l').angular == (0.0, 0.0, -0.5)
    assert k.press('J').linear == (0.0, 0.1, 0.0)  # holonomic strafe left
    assert k.press('>').linear == (-0.1, -0.1, 0.0)
    assert k.press('t').linear == (0.0, 0.0, 0.1)
    assert k.press('b').linear == (0.0, 0.0, -0.1)
    assert k.press('a').angular == (0.5, 0.0, 0.0)
    assert k.press('f').angular == (0.0, -0.5, 0.0)
    assert k.press('k').is_zero_twist       # any other key stops
    k.press('i')
    assert k.press('').is_zero_twist        # key timeout stops too


def test_keyboard_speed_scaling_and_clamp():
    k = KeyboardTeleop(speed=0.1, turn=0.5, max_speed=0.2)
    k.press('q')
    assert k.speed == pytest.approx(0.11) and k.turn == pytest.approx(0.55)
    k.press('x')
    assert k.speed == pytest.approx(0.099) and k.turn == pytest.approx(0.55)
    k.press('e')
    assert k.turn == pytest.approx(0.605)
    for _ in range(30):
        k.press('w')
    assert k.speed == pytest.approx(0.2)   # documented clamp at max_speed
    assert k.press('i').linear == (pytest.approx(0.2), 0.0, 0.0)
    # scaling keeps the current motion
    assert k.press('z').linear[0] == pytest.approx(0.18)


def test_keyboard_synergy_keys():
    k = KeyboardTeleop(synergy_step=0.25)
    k.press('i')
    c = k.press('g')
    assert c.synergy == pytest.approx(0.25) and c.is_zero_twist
    assert k.press('g').synergy == pytest.approx(0.5)
    assert k.press('h').synergy == pytest.approx(0.25)
    assert k.press('G').synergy == 1.0
    assert k.press('g').synergy == 1.0     # clamped at closed
    assert k.press('H').synergy == 0.0
    assert k.press('h').synergy == 0.0
    assert k.press('i').synergy is None     # motion keys leave the synergy alone
    k.set_synergy(float('nan'))
    assert k.synergy == 0.0
    k.set_synergy(2.0)
    assert k.synergy == 1.0


def test_keyboard_rejects_bad_speeds():
    with pytest.raises(ValueError, match='speed'):
        KeyboardTeleop(speed=float('nan'))
    with pytest.raises(ValueError, match='turn'):
        KeyboardTeleop(turn=-1.0)


def test_joy_default_axes_and_deadzone():
    j = JoyTeleop()
    axes = [0.5, 1.0, 0.0, -0.5, 0.02, 0.0]
    c = j.update(axes, [0] * 8, 0.05)
    assert c.linear == (pytest.approx(0.2), pytest.approx(0.1), 0.0)   # axis 1 -> x, axis 0 -> y
    assert c.angular == (0.0, 0.0, pytest.approx(-0.5))  # axis 3 -> yaw; 0.02 is in the deadzone
    assert c.synergy is None and j.problems == []


def test_joy_configurable_axes_scales_and_enable():
    cfg = JoyConfig(axes=(2, -1, -1, -1, 0, -1), scales=(-0.5, 1, 1, 1, 2.0, 1), enable_button=4)
    j = JoyTeleop(cfg)
    axes = [0.3, 0.0, 1.0]
    assert j.update(axes, [0] * 5, 0.02).is_zero_twist           # dead-man not held
    c = j.update(axes, [0, 0, 0, 0, 1], 0.02)
    assert c.linear == (pytest.approx(-0.5), 0.0, 0.0) and c.angular == (0.0, pytest.approx(0.6), 0.0)


def test_joy_synergy_buttons_integrate_and_clamp():
    j = JoyTeleop(JoyConfig(synergy_rate=2.0))
    close, open_, none = [1, 0], [0, 1], [0, 0]
    assert j.update([], close, 0.1).synergy == pytest.approx(0.2)
    assert j.update([], close, 0.1).synergy == pytest.approx(0.4)
    assert j.update([], none, 0.1).synergy is None
    assert j.update([], [1, 1], 0.1).synergy is None               # both held: no change
    assert j.update([], close, 5.0).synergy == pytest.approx(0.8)  # dt capped at 0.2 s
    assert j.update([], close, 0.2).synergy == 1.0
    assert j.update([], close, 0.2).synergy is None                # already closed
    assert j.update([], open_, 0.1).synergy == pytest.approx(0.8)
    assert j.update([], open_, float('nan')).synergy is None       # bad dt: no change


def test_joy_synergy_trigger_axis():
    j = JoyTeleop(JoyConfig(synergy_axis=2, synergy_axis_rest=1.0))
    assert j.update([0, 0, 1.0], [], 0.02).synergy is None         # at rest = open, unchanged
    assert j.update([0, 0, 0.0], [], 0.02).synergy == pytest.approx(0.5)
    assert j.update([0, 0, -1.0], [], 0.02).synergy == pytest.approx(1.0)
    assert j.update([0, 0, -3.0], [], 0.02).synergy is None        # clamped, still 1.0


def test_joy_bad_messages_are_reported_not_fatal():
    j = JoyTeleop(JoyConfig(synergy_axis=7))
    c = j.update([math.nan, math.inf], [], 0.02)
    assert c.is_zero_twist
    text = ' '.join(j.problems)
    assert 'axis 1 is inf' in text and 'axis 4 missing' in text and 'synergy axis 7 missing' in text
    assert 'button 0 missing' in text


def test_joy_config_validation():
    with pytest.raises(ValueError, match='6 entries'):
        JoyConfig(axes=(0, 1))
    with pytest.raises(ValueError, match='deadzone'):
        JoyConfig(deadzone=1.5)
    with pytest.raises(ValueError, match='integers'):
        JoyConfig(axes=(0, 1, 2, 3, 4, -2))


def test_teleop_twist_joy_names_drive_the_mapping():
    """teleop_twist_joy's axis_linear.x / scale_linear.x ... and require_enable_button configure the
    same mapping, so a user's teleop_twist_joy YAML works; unset names keep the node's own axes."""
    from softhand_sim.teleop.mapping import JoyConfig, JoyTeleop, with_twist_joy_names

    base = JoyConfig(enable_button=4)
    c = with_twist_joy_names(base, {'axis_linear.x': 1, 'scale_linear.x': 0.3, 'axis_angular.yaw': 0,
                                    'axis_linear.z': -2, 'scale_linear.z': 9.0})
    assert c.axes[0] == 1 and c.scales[0] == 0.3 and c.axes[5] == 0 and c.scales[5] == 0.5
    assert c.axes[2] == base.axes[2] and c.scales[2] == base.scales[2]     # not given: kept
    t = JoyTeleop(c)
    axes = [0.5, -1.0, 0.0, 0.0, 0.0]
    assert t.update(axes, [0, 0, 0, 0, 0], 0.0).linear == (0.0, 0.0, 0.0)  # dead-man not held
    cmd = t.update(axes, [0, 0, 0, 0, 1], 0.0)
    assert cmd.linear[0] == -0.3 and cmd.angular[2] == 0.25
    free = JoyTeleop(with_twist_joy_names(base, {'axis_linear.x': 1}, require_enable_button=False))
    assert free.update(axes, [0, 0, 0, 0, 0], 0.0).linear[0] == -0.5
