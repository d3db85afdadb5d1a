"""The simulated robot: drive rules, ground physics, energy, transform and flight, sensors."""

from __future__ import annotations

import math
from concurrent.futures import Future

import numpy as np
import pytest

from m4bt.clock import ManualClock
from m4bt.config import M4Config, apply_overrides
from m4bt.hardware.interfaces import RequestCanceledError, RequestRefusedError, Robot
from m4bt.perception.elevation_map import ElevationMap
from m4bt.sim.robot import SimRobot
from m4bt.sim.terrain import Box, Cloth, Ramp, Rubble
from m4bt.sim.world import Wall, World, WorldSpec, build_world
from m4bt.types import Mode, Pose2D, ReasonCode, Twist2D

START = Pose2D(1.0, 2.0, 0.0)


def lane(*features, size=(8.0, 4.0), start=START) -> World:
    """An 8 m x 4 m floor with ``features``; the robot starts at (1, 2) facing +x."""
    return build_world(WorldSpec(size_m=size, features=tuple(features), start=start))


def fast_motors(config: M4Config | None = None) -> M4Config:
    """The 14.8 V motor limit is still below 0.3 m/s; allow 40 rev/min so that 0.3 m/s is reachable."""
    return apply_overrides(config or M4Config(), {"drive": {"motor_max_rpm": 40.0}})


def drive(robot: SimRobot, twist: Twist2D, seconds: float, tick_s: float = 0.1) -> None:
    """Send ``twist`` every ``tick_s`` (as the tree does) for ``seconds`` of simulated time."""
    for _ in range(round(seconds / tick_s)):
        robot.send_velocity(twist)
        robot.step(tick_s)


@pytest.fixture(scope="module")
def floor() -> World:
    return lane()


def test_sim_robot_is_a_robot(floor: World) -> None:
    robot: Robot = SimRobot(floor, ManualClock())
    assert robot.mode() is Mode.GROUND
    assert robot.pose().distance_to(START.x, START.y) < 0.05


def test_free_floor_costs_150_joules_per_metre_at_0_3_mps(floor: World) -> None:
    robot = SimRobot(floor, ManualClock(), fast_motors())
    drive(robot, Twist2D(0.3, 0.0), 2.0)
    assert robot.wheel_speeds_mps() == pytest.approx((0.3, 0.3), abs=1e-3)
    energy_before, distance_before = robot.energy_j(), robot.status().ground_distance_m
    drive(robot, Twist2D(0.3, 0.0), 10.0)
    metres = robot.status().ground_distance_m - distance_before
    joules = robot.energy_j() - energy_before
    assert metres == pytest.approx(3.0, rel=1e-3)
    assert joules / 10.0 == pytest.approx(45.0, rel=1e-3)  # 45 W at 0.3 m/s
    assert joules / metres == pytest.approx(150.0, rel=1e-3)
    assert robot.energy_by_mode_j()["ground"] == pytest.approx(robot.energy_j())
    assert robot.truth().y == pytest.approx(START.y) and robot.truth().yaw == pytest.approx(0.0)


def test_the_motor_limit_saturates_speed_and_keeps_the_curvature(floor: World) -> None:
    config = M4Config()
    robot = SimRobot(floor, ManualClock(), config)
    drive(robot, Twist2D(0.3, 0.5), 3.0)
    left, right = robot.wheel_speeds_mps()
    top = config.drive.motor_max_rpm * 2 * math.pi * config.robot.wheel_radius_m / 60.0
    assert max(abs(left), abs(right)) == pytest.approx(top, rel=1e-3)  # 0.239 m/s, not 0.3 + w L / 2
    v, w = (left + right) / 2.0, (right - left) / config.robot.track_width_m
    assert w / v == pytest.approx(0.5 / 0.3, rel=1e-3)
    # The estimator reports the body's motion, as on the robot.
    assert robot.velocity().v_mps == pytest.approx(v, abs=0.02)
    assert robot.velocity().w_rad_s == pytest.approx(w, abs=0.03)


def test_wheels_accelerate_at_the_limit(floor: World) -> None:
    config = fast_motors()
    robot = SimRobot(floor, ManualClock(), config)
    robot.send_velocity(Twist2D(0.3, 0.0))
    robot.step(0.1)
    assert robot.wheel_speeds_mps()[0] == pytest.approx(config.sim.wheel_accel_limit_mps2 * 0.1)


def test_a_command_older_than_300_ms_stops_the_robot(floor: World) -> None:
    clock = ManualClock()
    robot = SimRobot(floor, clock)
    robot.send_velocity(Twist2D(0.2, 0.0))
    robot.step(0.3)
    assert robot.wheel_speeds_mps()[0] == pytest.approx(0.2)
    robot.step(0.04)  # past the timeout: braking at the acceleration limit
    assert robot.wheel_speeds_mps()[0] < 0.2
    robot.step(1.0)
    assert robot.wheel_speeds_mps() == (0.0, 0.0)
    stopped = robot.truth()
    robot.step(2.0)
    assert robot.truth() == stopped
    assert clock.now() == pytest.approx(3.34)


def test_a_step_above_the_clearance_stops_the_body_while_the_wheels_spin() -> None:
    world = lane(Box(3.0, 2.0, 0.4, 3.0, 0.2))  # face at x = 2.8, higher than 0.15 m
    robot = SimRobot(world, ManualClock())
    drive(robot, Twist2D(0.3, 0.0), 12.0)
    truth, odometry = robot.truth(), robot.wheel_odometry()
    assert odometry is not None
    front = truth.x + world.footprint.length_m / 2.0
    assert 2.7 < front <= 2.8  # the body stands at the face
    status = robot.status()
    assert status.blocked and status.in_contact and status.lethal_contacts == 1
    assert status.blocked_time_s > 5.0
    # The wheels kept turning: odometry runs on, the LIO pose and the estimator do not.
    assert odometry.pose.x - truth.x > 1.0
    assert status.wheel_distance_m - status.ground_distance_m > 1.0
    lio = robot.lio_pose()
    assert lio is not None and abs(lio.pose.x - truth.x) < 0.05
    assert abs(robot.velocity().v_mps) < 0.05 < odometry.twist.v_mps
    assert robot.estimate().slip.v_mps > 0.15
    # Spinning wheels draw power: energy per metre driven is far above 150 J/m.
    assert robot.energy_j() / status.ground_distance_m > 250.0


def test_a_step_below_the_clearance_is_climbed() -> None:
    world = lane(Box(3.0, 2.0, 0.4, 3.0, 0.1))
    robot = SimRobot(world, ManualClock())
    drive(robot, Twist2D(0.3, 0.0), 10.0)
    status = robot.status()
    assert robot.truth().x > 3.0
    assert status.lethal_contacts == 0 and not status.blocked
    assert status.ground_distance_m == pytest.approx(status.wheel_distance_m, rel=1e-6)


def test_slopes_beyond_the_limit_stall_and_gentler_ones_are_climbed() -> None:
    steep = SimRobot(lane(Ramp(2.0, 2.0, 0.0, 2.0, 1.5, 2.0 * math.tan(math.radians(31.0)))), ManualClock())
    drive(steep, Twist2D(0.3, 0.0), 10.0)
    status = steep.status()
    assert status.stalled and status.stalled_time_s > 5.0
    assert steep.truth().x < 2.3
    assert status.wheel_distance_m - status.ground_distance_m > 1.0
    assert status.lethal_contacts == 0
    gentle = SimRobot(lane(Ramp(2.0, 2.0, 0.0, 2.0, 1.5, 2.0 * math.tan(math.radians(17.0)))), ManualClock())
    drive(gentle, Twist2D(0.3, 0.0), 6.0)
    assert not gentle.status().stalled
    assert gentle.truth().x > 2.3
    assert gentle.truth_z_m() == pytest.approx(
        (gentle.truth().x - 2.0) * math.tan(math.radians(17.0)), abs=0.03
    )


def test_cloth_makes_the_wheels_slip_and_the_heading_wander() -> None:
    world = lane(Cloth(4.0, 2.0, 7.0, 3.5))
    robot = SimRobot(world, ManualClock())
    drive(robot, Twist2D(0.3, 0.0), 8.0)
    status = robot.status()
    odometry = robot.wheel_odometry()
    assert status.slipping and odometry is not None
    slip = 1.0 - status.ground_distance_m / status.wheel_distance_m
    assert slip == pytest.approx(M4Config().sim.cloth_slip_fraction, abs=0.05)
    assert odometry.pose.yaw == pytest.approx(0.0, abs=1e-9)  # the wheels turn alike ...
    assert abs(robot.truth().yaw) > 0.005  # ... the body does not go straight
    # Slip costs energy: more than 150 J per metre the body moved.
    assert robot.energy_j() / status.ground_distance_m > 180.0
    # Seeded: the same seed repeats the run exactly, another seed does not.
    again = SimRobot(world, ManualClock())
    drive(again, Twist2D(0.3, 0.0), 8.0)
    assert again.truth() == robot.truth()
    other = SimRobot(world, ManualClock(), apply_overrides(M4Config(), {"sim": {"seed": 9}}))
    drive(other, Twist2D(0.3, 0.0), 8.0)
    assert other.truth() != robot.truth()


def test_rubble_slips_more_than_cloth() -> None:
    world = lane(Rubble(4.5, 2.0, 3.5, 0.12, 4000, seed=1))
    robot = SimRobot(world, ManualClock())
    drive(robot, Twist2D(0.3, 0.0), 8.0)
    status = robot.status()
    assert status.slipping
    assert robot.truth().x > 1.8  # the stones are lower than the clearance: climbed, not blocking
    assert 1.0 - status.ground_distance_m / status.wheel_distance_m > M4Config().sim.cloth_slip_fraction


def test_each_new_contact_with_impassable_ground_counts_once() -> None:
    world = lane(Wall(3.0, 0.5, 3.0, 3.5, height_m=0.5))
    robot = SimRobot(world, ManualClock())
    drive(robot, Twist2D(0.3, 0.0), 8.0)
    assert robot.status().lethal_contacts == 1 and robot.status().in_contact
    drive(robot, Twist2D(-0.3, 0.0), 3.0)
    assert not robot.status().in_contact
    drive(robot, Twist2D(0.3, 0.0), 6.0)
    assert robot.status().lethal_contacts == 2
    first, second = robot.status().contacts
    assert 0.0 < first.stamp_s < 8.0 and 11.0 < second.stamp_s < 17.0
    # The footprint's front reaches the wall (x = 3) while the body's centre is short of it.
    for event in (first, second):
        assert 2.3 < event.x_m < 3.0


def test_the_world_edge_is_a_wall() -> None:
    robot = SimRobot(lane(), ManualClock())
    drive(robot, Twist2D(-0.3, 0.0), 6.0)
    assert robot.truth().x - robot.world.footprint.length_m / 2.0 >= 0.0
    assert robot.status().blocked and robot.status().lethal_contacts == 1


def test_against_a_face_the_robot_cannot_turn_but_can_back_away() -> None:
    world = lane(Box(3.0, 2.0, 0.4, 3.0, 0.3))
    robot = SimRobot(world, ManualClock())
    drive(robot, Twist2D(0.3, 0.0), 10.0)
    blocked = robot.truth()
    drive(robot, Twist2D(0.0, 1.0), 1.0)  # a front corner would swing into the face
    assert robot.truth().x == blocked.x and abs(robot.truth().yaw) < 0.02
    assert robot.status().blocked
    drive(robot, Twist2D(-0.2, 0.0), 2.0)
    assert robot.truth().x < blocked.x - 0.3 and not robot.status().in_contact


def test_stalled_on_a_slope_the_robot_still_turns() -> None:
    robot = SimRobot(lane(Ramp(2.0, 2.0, 0.0, 2.0, 3.0, 2.0 * math.tan(math.radians(35.0)))), ManualClock())
    drive(robot, Twist2D(0.3, 0.0), 8.0)
    stalled = robot.truth()
    assert robot.status().stalled
    drive(robot, Twist2D(0.2, 0.5), 1.0)  # still steeper than the limit along the new heading
    assert robot.truth().x == pytest.approx(stalled.x, abs=0.02)
    assert robot.truth().yaw > 0.15
    assert robot.status().stalled_time_s > 1.0


def refusal(future: Future[bool]) -> tuple[ReasonCode, str]:
    """The reason code and the kind (the message's first word) of a request refused at once."""
    error = future.exception(timeout=0)
    assert isinstance(error, RequestRefusedError), error
    return error.reason, str(error).split(":")[0]


def test_transform_takes_its_time_and_costs_one_c_t(floor: World) -> None:
    clock = ManualClock()
    config = M4Config()
    robot = SimRobot(floor, clock, config)
    done = robot.transform(Mode.AERIAL)
    assert not done.cancel()  # running: a transform cannot stop half-way
    assert refusal(robot.transform(Mode.AERIAL)) == (ReasonCode.TRANSFORM_REFUSED, "transform_while_busy")
    robot.send_velocity(Twist2D(0.3, 0.0))
    robot.step(config.sim.transform_duration_s - 0.02)
    assert not done.done() and robot.mode() is Mode.GROUND
    robot.step(0.02)
    assert done.result() is True and robot.mode() is Mode.AERIAL
    assert clock.now() == pytest.approx(config.sim.transform_duration_s)
    assert robot.energy_by_mode_j()["transform"] == pytest.approx(config.energy.transform_energy_j)
    assert robot.energy_by_mode_j()["ground"] == 0.0
    assert robot.truth() == START  # commands are refused while transforming and in aerial mode
    robot.send_velocity(Twist2D(0.3, 0.0))
    robot.step(1.0)
    assert robot.truth() == START
    assert robot.status().refused["velocity_outside_ground_mode"] == 2
    assert robot.transform(Mode.AERIAL).result() is True  # already there


def test_a_transform_ends_at_its_exact_time_between_drive_cycles(floor: World) -> None:
    clock = ManualClock()
    config = apply_overrides(M4Config(), {"sim": {"transform_duration_s": 2.345}})
    robot = SimRobot(floor, clock, config)
    ended = []
    robot.transform(Mode.AERIAL).add_done_callback(lambda _: ended.append(clock.now()))
    robot.step(3.0)
    assert ended == [pytest.approx(2.345, abs=1e-9)]
    assert robot.energy_by_mode_j()["transform"] == pytest.approx(config.energy.transform_energy_j)


def test_flight_goes_straight_at_1_5_mps_and_600_w_then_lands() -> None:
    world = lane(Wall(4.0, 0.2, 4.0, 3.8, height_m=0.6), size=(10.0, 4.0))
    clock = ManualClock()
    config = M4Config()
    robot = SimRobot(world, clock, config)
    assert refusal(robot.fly_to(8.0, 2.0)) == (ReasonCode.FLIGHT_REFUSED, "flight_outside_aerial_mode")
    robot.transform(Mode.AERIAL)
    robot.step(config.sim.transform_duration_s)
    assert refusal(robot.fly_to(20.0, 2.0)) == (ReasonCode.FLIGHT_REFUSED, "landing_outside_world")
    assert refusal(robot.fly_to(4.0, 2.0)) == (ReasonCode.FLIGHT_REFUSED, "landing_not_free")  # a wall
    assert robot.status().refused["landing_not_free"] == 1
    start_s = clock.now()
    landed = robot.fly_to(8.0, 2.0)
    altitudes = []
    while not landed.done():
        robot.step(0.1)
        altitudes.append(robot.truth_z_m())
    assert landed.result() is True
    cruise_z = 0.6 + config.flight.clearance_m
    expected_s = 2 * cruise_z / config.flight.vertical_speed_mps + 7.0 / config.energy.flight_speed_mps
    assert clock.now() - start_s == pytest.approx(expected_s, abs=0.1)
    assert max(altitudes) == pytest.approx(cruise_z, abs=1e-6)
    assert robot.truth().x == pytest.approx(8.0) and robot.truth().y == pytest.approx(2.0)
    assert robot.truth_z_m() == pytest.approx(0.0, abs=0.01)
    assert robot.energy_by_mode_j()["aerial"] == pytest.approx(
        config.energy.flight_power_w * expected_s, rel=0.02
    )
    assert robot.status().flight_distance_m == pytest.approx(7.0)
    assert robot.status().lethal_contacts == 0 and robot.status().flights == 1
    back = robot.transform(Mode.GROUND)
    robot.step(config.sim.transform_duration_s)
    assert back.result() is True and robot.mode() is Mode.GROUND
    assert robot.energy_by_mode_j()["transform"] == pytest.approx(2 * config.energy.transform_energy_j)
    # On the ground again the estimator has caught up with the LIO at the landing point.
    robot.step(1.0)
    assert robot.pose().distance_to(8.0, 2.0) < 0.1
    drive(robot, Twist2D(0.2, 0.0), 2.0)
    assert robot.truth().x > 8.2


def flying_robot(world: World, config: M4Config) -> tuple[SimRobot, ManualClock]:
    clock = ManualClock()
    robot = SimRobot(world, clock, config)
    robot.transform(Mode.AERIAL)
    robot.step(config.sim.transform_duration_s)
    return robot, clock


def test_a_cancelled_flight_lands_at_once_below_the_robot() -> None:
    config = M4Config()
    robot, clock = flying_robot(lane(size=(10.0, 4.0)), config)
    landed = robot.fly_to(8.0, 2.0)
    climb_s = config.flight.clearance_m / config.flight.vertical_speed_mps
    robot.step(climb_s + 2.0)  # 2 s into the cruise: 3 m along
    assert robot.truth().x == pytest.approx(4.0, abs=0.05)
    assert landed.cancel() and landed.cancelled()  # the leaf's halt
    assert robot.status().flights == 0  # still in the air: it descends where it is
    robot.step(climb_s + 0.1)
    assert robot.truth().x == pytest.approx(4.0, abs=0.05) and robot.truth_z_m() == pytest.approx(
        0.0, abs=0.01
    )
    assert robot.status().flights == 1 and robot.status().flight_distance_m == pytest.approx(3.0, abs=0.05)
    flown_s = clock.now() - config.sim.transform_duration_s
    assert robot.energy_by_mode_j()["aerial"] == pytest.approx(
        config.energy.flight_power_w * flown_s, rel=0.05
    )
    assert not robot.transform(Mode.GROUND).done()  # not busy any more: not refused at once


def test_a_flight_cancelled_through_the_robot_fails_with_canceled_on_touch_down() -> None:
    config = M4Config()
    robot, _ = flying_robot(lane(Wall(4.0, 0.2, 4.0, 3.8, height_m=0.6), size=(10.0, 4.0)), config)
    landed = robot.fly_to(8.0, 2.0)
    robot.step(0.5)  # climbing at the start point
    assert robot.cancel_flight() and not robot.cancel_flight()  # a second cancel changes nothing
    while not landed.done():
        robot.step(0.1)
    with pytest.raises(RequestCanceledError, match="landed at"):
        landed.result()
    assert robot.truth().x == pytest.approx(1.0) and robot.truth_z_m() == pytest.approx(0.0, abs=0.01)
    # Over the wall the ground below is not free: the robot flies on and lands at its target.
    again = robot.fly_to(8.0, 2.0)
    while robot.truth().x < 4.0:
        robot.step(0.05)
    assert not robot.cancel_flight()
    assert robot.status().refused["flight_cancel_not_over_free_ground"] == 1
    while not again.done():
        robot.step(0.1)
    assert again.result() is True and robot.truth().x == pytest.approx(8.0)


def test_point_cloud_is_the_newest_scan_in_the_body_frame_with_the_lio_pose() -> None:
    world = lane(Box(3.0, 2.0, 0.5, 0.5, 0.2))
    config = apply_overrides(M4Config(), {"sim": {"lidar_points_per_scan": 4000}})
    robot = SimRobot(world, ManualClock(), config)
    robot.step(0.35)
    frame = robot.point_cloud()
    assert frame is not None and robot.point_cloud() is None
    assert frame.stamp_s == pytest.approx(0.3)
    assert robot.scans_skipped == 3
    assert frame.points.dtype == np.float32 and frame.points.shape[1] == 3
    assert frame.points.shape[0] > 2000
    lio = robot.lio_pose()
    assert lio is not None and frame.pose == lio.pose
    # The box's top, 2 m ahead of the body and 0.2 m high, shows in body coordinates.
    on_box = (np.abs(frame.points[:, 0] - 2.0) < 0.2) & (np.abs(frame.points[:, 1]) < 0.2)
    assert on_box.any() and np.median(frame.points[on_box, 2]) == pytest.approx(0.2, abs=0.05)


def test_step_sets_the_clock_to_each_substep_and_catches_up(floor: World) -> None:
    clock = ManualClock(10.0)
    robot = SimRobot(floor, clock)
    seen = []
    done = robot.transform(Mode.AERIAL)
    done.add_done_callback(lambda _: seen.append(clock.now()))
    robot.step(5.0)
    assert seen == [pytest.approx(10.0 + M4Config().sim.transform_duration_s)]
    clock.advance(1.0)  # someone else moved the clock: that second is simulated too
    robot.step(0.5)
    assert clock.now() == pytest.approx(16.5)
    samples = robot.trajectory
    assert samples[0].stamp_s == 10.0 and samples[-1].stamp_s == pytest.approx(16.5)
    assert np.diff([s.stamp_s for s in samples]) == pytest.approx(np.full(len(samples) - 1, 0.1))
    assert samples[-1].mode is Mode.AERIAL


def test_bad_input_is_refused(floor: World) -> None:
    robot = SimRobot(floor, ManualClock())
    robot.send_velocity(Twist2D(math.nan, 0.0))
    robot.step(0.5)
    assert robot.truth() == START
    assert robot.status().refused["velocity_rejected_by_drive"] == 1
    with pytest.raises(ValueError, match="dt_s"):
        robot.step(-0.1)
    wider = apply_overrides(M4Config(), {"robot": {"wheelbase_m": 0.5}})
    with pytest.raises(ValueError, match="built for another robot"):
        SimRobot(floor, ManualClock(), wider)


def test_the_scans_map_the_world_through_the_real_elevation_map() -> None:
    config = M4Config()
    world = lane(Box(3.0, 2.0, 0.5, 0.5, 0.12))
    robot = SimRobot(world, ManualClock(), config)
    elevation_map = ElevationMap(config.elevation_map, "cpu")
    for _ in range(15):
        robot.send_velocity(Twist2D(0.2, 0.0))
        robot.step(0.1)
        frame = robot.point_cloud()
        assert frame is not None
        stats = elevation_map.update(frame.points, frame.sensor_origin, frame.pose, frame.stamp_s)
        assert stats.rejected_pose == 0 and stats.fused > 5000
    heights = elevation_map.elevation.cpu().numpy()
    origin_x, origin_y = elevation_map.grid_origin
    resolution = elevation_map.resolution_m

    def mapped(x: float, y: float) -> float:
        return float(heights[int((y - origin_y) / resolution), int((x - origin_x) / resolution)])

    assert mapped(3.0, 2.0) == pytest.approx(0.12, abs=0.02)
    assert mapped(2.2, 2.0) == pytest.approx(0.0, abs=0.02)
