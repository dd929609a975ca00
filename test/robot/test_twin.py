"""The digital twin's coupling (twin.py) without ROS: ctu_crs -> pty -> MARS emulator -> MuJoCo.

The unit conversions are checked against ctu_crs's own; the emulator's external clock and its
gripper sensor feedback on their own; then the real driver (through Crs97Arm) homes the twin,
moves it above a cube, down, closes the gripper on the cube and lifts it: the MuJoCo arm must
follow the emulated axes, the fingers must stop on the cube (the driver then reads the cube's
width on the gripper's ADC, not the command) and the cube must come up by contact alone.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np
import pytest

from cube_sorter_robot import mjcf
from cube_sorter_robot import scene as scene_module
from cube_sorter_robot.crs97_arm import Crs97Arm, gripper_adc_to_opening_m, gripper_opening_m_to_adc
from cube_sorter_robot.kinematics import CrsKinematics, Tool
from cube_sorter_robot.mars_emulator import MarsEmulator
from cube_sorter_robot.mujoco_backend import SimRunner
from cube_sorter_robot.twin import TwinSim, irc_to_rad, rad_to_irc

ctu_crs = pytest.importorskip("ctu_crs")


def test_irc_conversion_is_ctu_crs_own():
    robot = ctu_crs.CRS97(tty_dev=None)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = robot.q_min + rng.random(6) * (robot.q_max - robot.q_min)
        assert np.array_equal(np.rint(rad_to_irc(q)), robot._joint_values_to_irc(q))
        irc = robot._joint_values_to_irc(q)
        assert np.allclose(irc_to_rad(irc), robot._irc_to_joint_values(irc), atol=1e-12)
    assert np.allclose(irc_to_rad(rad_to_irc(robot.q_home)), robot.q_home, atol=1e-12)


def test_gripper_mapping_is_the_crs97_backends():
    arm_max = 0.08
    assert gripper_adc_to_opening_m(48, arm_max) == pytest.approx(0.0)
    assert gripper_adc_to_opening_m(1001, arm_max) == pytest.approx(arm_max)
    for opening in (0.0, 0.012, 0.03, 0.04, 0.065, 0.08):
        assert gripper_adc_to_opening_m(gripper_opening_m_to_adc(opening, arm_max), arm_max) == pytest.approx(opening)


def test_external_clock_stands_still_until_advanced_and_plant_feedback_is_reported():
    with MarsEmulator(external_clock=True, initial_gripper_adc=600.0) as emu:
        time.sleep(0.05)
        assert emu.snapshot().emulated_time_s == 0.0
        snap = emu.advance(0.25)
        assert snap.emulated_time_s == pytest.approx(0.25)
        emu.set_gripper_feedback(520.0)
        snap = emu.snapshot()
        assert snap.gripper_adc == 520.0 and snap.gripper_setpoint_adc == 600.0
    with MarsEmulator(time_scale=1.0) as emu, pytest.raises(RuntimeError, match="external_clock"):
        emu.advance(0.1)


def one_cube_scene():
    cube = scene_module.CubeSpec("cube_00", 10, 0.45, -0.15, 0.3, 0)
    return dataclasses.replace(scene_module.scene_template("twin"), cubes=(cube,), boxes=())


class Recorder:
    """Keeps the largest |joint 1| angle the MuJoCo arm reached and every slice's sim time."""

    def __init__(self):
        self.max_q1 = 0.0
        self.lock = threading.Lock()

    def __call__(self, snap) -> None:
        with self.lock:
            self.max_q1 = max(self.max_q1, abs(float(snap.q_rad[0])))


def line_points(kin, q_seed, p_from, p_to, yaw, duration_s, n=10):
    points, q = [], q_seed
    for i in range(1, n + 1):
        p = p_from + (p_to - p_from) * i / n
        q = kin.ik_down(*p, yaw, seed_q=q)[0]
        points.append((duration_s * i / n, q))
    return points


def test_the_driver_homes_the_twin_and_picks_a_cube_by_contact():
    scene = one_cube_scene()
    sim = TwinSim(scene)
    runner = SimRunner(sim, real_time_factor=20.0, idle_real_time_factor=20.0, idle_always=True)
    recorder = Recorder()
    runner.start(recorder)
    arm = Crs97Arm(sim.tty_path)
    try:
        status = arm.initialize(home=True, timeout_s=120.0)
        assert status.state == "idle" and status.initialized, status
        # hard home took joint 1 to its home mark (IRC 0, 164 deg) and soft home back: in MuJoCo
        home_mark_q1 = float(irc_to_rad(np.zeros(6))[0])
        assert recorder.max_q1 > abs(home_mark_q1) - 0.01
        with runner._lock:
            q_world = sim.world.index.arm_q(sim.data)
            emulated, simulated = sim.last_unit.emulated_time_s, sim.time_s
        assert simulated == pytest.approx(emulated, abs=1e-6) and simulated > 10.0
        assert np.allclose(q_world, ctu_crs.CRS97(tty_dev=None).q_home, atol=2e-3)

        kin = CrsKinematics(tool=Tool.from_offset(mjcf.TCP_OFFSET_M))
        size = scene.cube_size_m
        start = np.array((0.45, -0.15, size / 2))
        above = start + (0.0, 0.0, 0.10)
        yaw = 0.3 + math.pi  # the fingers close along TCP x: across the cube's faces
        q_above = kin.ik_down(*above, yaw, seed_q=arm.joint_positions())[0]
        assert arm.execute([(3.0, q_above)], timeout_s=60.0).state == "idle"
        with runner._lock:
            assert np.max(np.abs(sim.world.index.arm_q(sim.data) - q_above)) < 2e-3
        assert arm.gripper(0.065, timeout_s=30.0).state == "idle"
        assert arm.execute(line_points(kin, q_above, above, start, yaw, 2.0), timeout_s=60.0).state == "idle"

        status = arm.gripper(size - 0.01, timeout_s=30.0)  # as the coordinator closes: squeeze
        assert status.state == "idle", status
        # the fingers stopped on the cube: the ADC the driver read is the cube's width
        assert arm.gripper_opening_m() == pytest.approx(size, abs=1.5e-3)
        setpoint = sim.last_unit.gripper_setpoint_adc
        assert gripper_adc_to_opening_m(setpoint) == pytest.approx(size - 0.01, abs=2e-4)

        q_down = arm.joint_positions()
        assert arm.execute(line_points(kin, q_down, start, above, yaw, 2.0), timeout_s=60.0).state == "idle"
        time.sleep(0.1)
        with runner._lock:
            cube_z = float(sim.data.xpos[sim.world.cube_bodies[0][1]][2])
        assert cube_z > start[2] + 0.09  # lifted by the pads' contact and friction
        assert sim.emulator.rejected_commands == []
    finally:
        arm.close()
        runner.close()
