"""End-to-end tests of ``Crs97Arm`` and of ``ctu_crs`` itself against the MARS emulator.

No serial line exists here: :class:`MarsEmulator` answers on a pty what the MARS 8 unit
would, and ``ctu_crs.CRS97(tty_dev=emulator.tty_path)`` talks to it unchanged. The emulator
runs ``TIME_SCALE`` times faster than real time, so homing (about 23 s on the real arm) takes
half a second.
"""
from __future__ import annotations

import collections
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cube_sorter_robot.crs97_arm import Crs97Arm
from cube_sorter_robot.mars_emulator import IRC_PER_DEG, MarsEmulator

ctu_crs = pytest.importorskip("ctu_crs")

TIME_SCALE = 50.0
#: Half an IRC count per joint [rad]: the driver rounds targets to whole counts.
HALF_IRC_RAD = np.deg2rad(0.5 / np.abs(IRC_PER_DEG))


def wait_for(predicate, timeout_s: float = 5.0, step_s: float = 0.005) -> bool:
    """Poll ``predicate`` until true or the deadline (the system under test runs threads)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return bool(predicate())


@pytest.fixture
def emulator():
    emu = MarsEmulator(time_scale=TIME_SCALE)
    try:
        yield emu
    finally:
        emu.close()


@pytest.fixture
def driver(emulator):
    """``ctu_crs.CRS97`` on the emulator, initialised with hard and soft home."""
    robot = ctu_crs.CRS97(tty_dev=emulator.tty_path)
    try:
        robot.initialize(home=True)
        yield robot
    finally:
        robot.close()


def make_arm(emulator: MarsEmulator, **kwargs) -> Crs97Arm:
    options = dict(expected_speedup=TIME_SCALE, io_timeout_s=1.0, motion_timeout_margin_s=1.0,
                   poll_period_s=0.005)
    options.update(kwargs)
    return Crs97Arm(emulator.tty_path, **options)


@pytest.fixture
def arm(emulator):
    """An initialised (homed) Crs97Arm on the emulator."""
    arm = make_arm(emulator)
    try:
        status = arm.initialize(home=True, timeout_s=10.0)
        assert status.state == "idle" and status.initialized, status
        yield arm
    finally:
        arm.close()


def long_trajectory(arm: Crs97Arm, duration_s: float = 25.0):
    """One slow move of joint 1 by 1.2 rad: ``duration_s`` emulated seconds."""
    q0 = arm.joint_positions()
    return q0, [(duration_s, q0 + np.array([1.2, 0.0, 0.0, 0.0, 0.0, 0.0]))]


# ---------------------------------------------------------------------------- the driver itself
def test_driver_homes_and_reads_back_a_move(emulator, driver):
    snapshot = emulator.snapshot()
    assert snapshot.homed == (True,) * 6
    log = list(emulator.command_log)
    # Hard home in the driver's blocks B; A, C; D, E, F, each followed by R:, then soft home.
    order = [log.index(c) for c in ("HHB:", "HHA:", "HHC:", "HHD:", "HHE:", "HHF:")]
    assert order == sorted(order)
    assert log[order[0] + 1] == "R:" and log[order[2] + 1] == "R:"
    assert any(line.startswith("COORDMV:") for line in log[order[-1]:])
    np.testing.assert_allclose(driver.get_q(), driver.q_home, atol=1e-12 + HALF_IRC_RAD.max())

    q_target = driver.q_home + np.array([0.3, -0.2, 0.25, 0.6, -0.4, 1.1])
    driver.move_to_q(q_target)
    assert driver.in_motion()
    driver.wait_for_motion_stop()
    assert not driver.in_motion()
    assert np.all(np.abs(driver.get_q() - q_target) <= HALF_IRC_RAD + 1e-12)
    # Every line the driver sent was understood.
    assert emulator.rejected_commands == []


def test_unit_refuses_a_target_outside_its_range(emulator, driver):
    q_irc = driver._joint_values_to_irc(driver.q_home)
    q_irc[1] = 150000  # joint B's encoder range is [-100000, 100000]
    driver._mars.coordmv(q_irc)
    assert driver._mars.wait_ready() is False  # the unit answers FAIL!
    with pytest.raises(Exception, match="error"):
        driver.in_motion()  # check_ready: status word has the error bit
    driver.reset_motors()  # PURGE clears it
    assert driver.in_motion() is False
    np.testing.assert_allclose(driver.get_q(), driver.q_home, atol=HALF_IRC_RAD.max())


# ---------------------------------------------------------------------------- Crs97Arm
def test_arm_initialises_with_homing(emulator, arm):
    status = arm.status()
    assert (status.state, status.initialized) == ("idle", True)
    assert emulator.snapshot().homed == (True,) * 6
    np.testing.assert_allclose(arm.joint_positions(), np.deg2rad([0, 0, -45, 0, -45, 0]),
                               atol=HALF_IRC_RAD.max())


def test_arm_executes_a_three_point_trajectory(emulator, arm):
    q0 = arm.joint_positions()
    points = [
        (1.0, q0 + np.array([0.10, 0.05, -0.05, 0.2, 0.1, -0.3])),
        (2.5, q0 + np.array([0.25, 0.10, -0.10, 0.4, 0.2, -0.6])),
        (4.0, q0 + np.array([0.30, 0.00, 0.10, 0.1, -0.2, 0.5])),
    ]
    t_start_s = emulator.snapshot().emulated_time_s
    trajectory_id = arm.start(points)
    assert arm.status().state == "moving"
    status = arm.wait(timeout_s=10.0)
    assert status.state == "idle", status
    assert status.trajectory_id == trajectory_id and status.trajectory_finished
    assert np.all(np.abs(arm.joint_positions() - points[-1][1]) <= HALF_IRC_RAD + 1e-12)
    # point_times: the unit took at least the planned 4 s (emulated).
    assert emulator.snapshot().emulated_time_s - t_start_s >= 4.0
    assert emulator.rejected_commands == []


def test_arm_gripper_opens_and_closes(emulator, arm):
    assert arm.opening_m_to_gripper_adc(0.0) == 48
    assert arm.opening_m_to_gripper_adc(arm.gripper_opening_max_m) == 1001
    status = arm.gripper(arm.gripper_opening_max_m, timeout_s=10.0)
    assert status.state == "idle", status
    assert emulator.snapshot().gripper_adc == pytest.approx(1001)
    status = arm.gripper(0.0, timeout_s=10.0)
    assert status.state == "idle", status
    assert emulator.snapshot().gripper_adc == pytest.approx(48)
    # A cube between the fingers: closing stops on it; the arm still settles.
    arm.gripper(0.06, timeout_s=10.0)
    emulator.set_gripper_object(520.0)
    status = arm.gripper(0.0, timeout_s=10.0)
    assert status.state == "idle", status
    assert emulator.snapshot().gripper_adc == pytest.approx(520.0)
    assert "ADC 520" in status.message
    with pytest.raises(ValueError, match="outside"):
        arm.gripper(0.2)
    with pytest.raises(ValueError, match="finite"):
        arm.gripper(float("nan"))


def test_injected_fail_becomes_an_error_status(emulator, arm):
    _, points = long_trajectory(arm)
    arm.start(points)
    emulator.inject_fault("FAIL!", axis="B", delay_s=0.05)
    status = arm.wait(timeout_s=10.0)
    assert status.state == "error", status
    assert "Check ready: error" in status.message or "FAIL!" in status.message
    assert not status.trajectory_finished
    with pytest.raises(RuntimeError, match="reset"):
        arm.start(points)
    # The worker survived: reset clears the error and the arm moves again.
    assert arm.reset(timeout_s=5.0).state == "idle"
    q0 = arm.joint_positions()
    status = arm.execute([(0.5, q0 + 0.05)], timeout_s=10.0)
    assert status.state == "idle" and status.trajectory_finished, status


def test_fail_while_idle_is_reported_at_the_next_start(emulator, arm):
    emulator.inject_fault("FAIL!", axis="D")
    q0 = arm.joint_positions()
    status = arm.execute([(0.5, q0 + 0.05)], timeout_s=10.0)
    assert status.state == "error" and "error" in status.message, status


def test_target_beyond_limits_is_refused(emulator, arm):
    q_before = emulator.q_irc()
    moves_before = sum(line.startswith("COORDMV") for line in emulator.command_log)
    q = arm.joint_positions()
    q[1] = arm.q_max_rad[1] + 0.01
    with pytest.raises(ValueError, match="joint 2 .* outside its limits"):
        arm.start([(1.0, q)])
    assert arm.status().state == "idle"
    np.testing.assert_array_equal(emulator.q_irc(), q_before)
    assert sum(line.startswith("COORDMV") for line in emulator.command_log) == moves_before


@pytest.mark.parametrize(
    "points, match",
    [
        ([], "at least one point"),
        ([(1.0, np.zeros(5))], "6 values"),
        ([(1.0, np.full(6, np.nan))], "NaN"),
        ([(1.0, np.zeros(6)), (1.0, np.zeros(6))], "does not increase"),
        ([(-1.0, np.zeros(6))], ">= 0"),
        ([(1.0,)], r"\(t_s, q_rad\)"),
    ],
)
def test_malformed_trajectories_are_refused(emulator, points, match):
    # Checked before anything else, so no initialisation is needed.
    with make_arm(emulator) as arm:
        with pytest.raises(ValueError, match=match):
            arm.start(points)
        assert arm.status().state == "idle"
    assert emulator.command_log == collections.deque()


def test_stop_halts_at_once(emulator, arm):
    q0, points = long_trajectory(arm)
    arm.start(points)
    assert wait_for(lambda: arm.joint_positions()[0] > q0[0] + 0.01)
    arm.stop()
    status = arm.wait(timeout_s=5.0)
    assert status.state == "idle" and "stopped" in status.message, status
    assert not status.trajectory_finished
    halted = emulator.q_irc()
    time.sleep(0.1)  # 5 emulated seconds: a moving arm would have gone on
    np.testing.assert_array_equal(emulator.q_irc(), halted)
    assert arm.joint_positions()[0] < points[-1][1][0] - 0.1
    # Not latched in Crs97Arm: the next trajectory runs.
    status = arm.execute([(0.5, arm.joint_positions() + 0.02)], timeout_s=10.0)
    assert status.state == "idle" and status.trajectory_finished, status


def test_stalled_motion_times_out(emulator, arm):
    q0 = arm.joint_positions()
    arm.start([(0.5, q0 + 0.2)])
    emulator.inject_fault("stall")
    status = arm.wait(timeout_s=10.0)
    assert status.state == "error" and "did not stop within" in status.message, status
    emulator.clear_faults()
    assert arm.reset(timeout_s=5.0).state == "idle"


def test_silent_unit_gives_an_error_status_not_a_hang(emulator):
    emulator.inject_fault("silent")
    with make_arm(emulator, io_timeout_s=0.3) as arm:
        status = arm.initialize(timeout_s=5.0)
        assert status.state == "error" and "no answer" in status.message, status
        assert not status.initialized
        with pytest.raises(RuntimeError, match="not initialised"):
            arm.start([(1.0, np.zeros(6))])


def test_missing_device_gives_an_error_status(tmp_path):
    with Crs97Arm(str(tmp_path / "no-such-tty"), io_timeout_s=0.3) as arm:
        status = arm.initialize(timeout_s=5.0)
        assert status.state == "error" and "no-such-tty" in status.message, status


def test_emulator_command_line_prints_the_pty_and_stops_on_sigint(repo_root):
    env = dict(os.environ, PYTHONPATH=str(repo_root / "src" / "cube_sorter_robot"))
    with subprocess.Popen([sys.executable, "-m", "cube_sorter_robot.mars_emulator"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as proc:
        try:
            tty_path = proc.stdout.readline().strip()
            assert tty_path.startswith("/dev/") and os.path.exists(tty_path)
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=5.0) == 0
            assert "Traceback" not in proc.stderr.read()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_emulator_refuses_bad_parameters():
    with pytest.raises(ValueError, match="time_scale"):
        MarsEmulator(time_scale=0.0)
    with pytest.raises(ValueError, match="initial_q_irc"):
        MarsEmulator(initial_q_irc=[0, 0, 0])
    with MarsEmulator() as emu:
        with pytest.raises(ValueError, match="fault kind"):
            emu.inject_fault("meltdown")
        with pytest.raises(ValueError, match="position_adc"):
            emu.set_gripper_object(float("inf"))
