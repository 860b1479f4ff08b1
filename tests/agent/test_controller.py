from __future__ import annotations

import math

import pytest

from swarm.agent.controller import ESCAPES, PathFollower, Recovery, StuckDetector


def drive(follower, x, y, yaw, seconds, dt=0.05):
    """Integrate unicycle kinematics from the follower's wheel commands (an ideal robot)."""
    for _ in range(int(seconds / dt)):
        left, right = follower.command(x, y, yaw)
        assert max(abs(left), abs(right)) <= follower.max_wheel_speed + 1e-9
        v, w = (left + right) / 2, (right - left) / follower.wheel_base
        x, y, yaw = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw + w * dt
    return x, y, yaw


def test_follows_an_l_shaped_path_to_its_end():
    f = PathFollower(wheel_base=0.4, max_wheel_speed=1.0)
    f.set_path([(0, 0), (5, 0), (5, 5)])
    x, y, _ = drive(f, 0.0, 0.0, 0.0, seconds=15)
    assert math.hypot(x - 5, y - 5) < 0.5


def test_turns_in_place_when_facing_away():
    f = PathFollower(wheel_base=0.4, max_wheel_speed=1.0)
    f.set_path([(0, 0), (-5, 0)])
    left, right = f.command(0.0, 0.0, 0.0)
    assert left == -right != 0


def test_turning_in_place_has_hysteresis():
    f = PathFollower(wheel_base=0.4, max_wheel_speed=1.0, turn_in_place=1.0, turn_done=0.3)
    f.set_path([(0, 0), (0, 5)])                       # the path heads +y
    left, right = f.command(0.0, 0.0, 1.5708 - 1.2)    # 1.2 rad off: turn on the spot
    assert left == -right
    left, right = f.command(0.0, 0.0, 1.5708 - 0.6)    # 0.6 rad off: keep turning
    assert left == -right
    left, right = f.command(0.0, 0.0, 1.5708 - 0.2)    # within 0.3 rad: drive
    assert left > 0 and right > 0


def test_turn_distance_is_what_a_turn_on_the_spot_costs():
    """turn_distance: how far the robot would have driven at full speed in the time the turn
    takes; the ideal robot turning on the spot until it is within turn_done of the path needs
    that share of it."""
    f = PathFollower(wheel_base=0.4, max_wheel_speed=1.0)
    f.set_path([(0, 0), (-5, 0)])
    assert f.turn_distance(0.0, 0.0, 0.0, 5.0, 0.0) == 0.0
    whole = f.turn_distance(0.0, 0.0, 0.0, -5.0, 0.0)
    assert whole == pytest.approx(math.pi * 0.4 / 1.2)
    yaw, t, dt = 0.0, 0.0, 0.001
    while True:
        left, right = f.command(0.0, 0.0, yaw)
        if left != -right:
            break
        yaw, t = yaw + (right - left) / f.wheel_base * dt, t + dt
    spot = whole * (math.pi - f.turn_done) / math.pi / f.max_wheel_speed
    assert t == pytest.approx(spot, rel=0.01)


def test_off_path_is_the_distance_to_the_path_ahead():
    f = PathFollower(wheel_base=0.4, max_wheel_speed=1.0)
    f.set_path([(0, 0), (10, 0)])
    f.command(3.0, 2.0, 0.0)
    assert f.off_path == pytest.approx(2.0)
    f.set_path([(0, 0), (4, 0), (4, 4)])
    f.command(4.5, 3.0, 0.0)                     # past the corner: only the leg ahead counts
    assert f.off_path == pytest.approx(0.5)
    f.command(0.0, 1.0, 0.0)                     # the index never goes back
    assert f.off_path == pytest.approx(4.0)


def test_stuck_detector_needs_patience_and_commanded_motion():
    s = StuckDetector(radius=0.1, turn=0.3, patience=1.0)
    assert not any(s.update(t * 0.1, 0.0, 0.001 * t, 0.0, True) for t in range(10))
    assert s.update(1.0, 0.0, 0.01, 0.0, True)          # a second in place, wheels turning
    s.reset()
    assert not s.update(2.0, 0.0, 0.0, 0.0, True)
    assert not s.update(3.5, 0.5, 0.0, 0.0, True)       # moved away: a new anchor
    assert not s.update(5.0, 0.5, 0.0, 0.0, False)      # not commanded: not stuck
    assert not s.update(5.5, 0.5, 0.0, 0.0, True)
    assert not s.update(6.5, 0.5, 0.0, 0.5, True)       # turning on the spot is going somewhere
    assert not s.update(7.0, 0.5, 0.0, 0.6, True)
    assert s.update(7.6, 0.52, 0.0, 0.6, True)


def test_stuck_again_at_one_spot_the_escapes_take_turns_ending_with_forward():
    r = Recovery(cruise_speed=1.0)
    commands = []
    t = 0.0
    for _ in range(5):                 # wheels commanded, the robot going nowhere
        while (started := r.update(t, 1.0, 2.0, 0.0, False, (1.0, 1.0))) is None:
            t += 0.05
        assert started == "stuck"
        commands.append(r.command)
        t = r.until
    back, left, right, forward = (escape for escape, _ in ESCAPES)
    assert commands == [back, left, right, forward, back]
    while r.update(t, 5.0, 2.0, 0.0, False, (1.0, 1.0)) is None:   # stuck somewhere else
        t += 0.05
    assert r.command == back and r.escapes == 0
