"""The digital twin of the real cell: the MARS emulator's axes drive the MuJoCo world (no rclpy).

On the real cell robot_node's crs97 backend drives ``ctu_crs`` over a serial line into the MARS 8
control unit, and the unit's servos move the arm. Here :class:`TwinSim` owns a
:class:`~cube_sorter_robot.mars_emulator.MarsEmulator` (on a pseudo-terminal, the driver's
``tty_dev``) and the MuJoCo world of a scene (:class:`~cube_sorter_robot.mujoco_backend.MujocoSim`,
the same world the mujoco backend simulates), both on one clock: every physics step first
advances the emulator by the step's length (``external_clock``), so emulated time is sim time.
Then

* the arm: each joint's position servo tracks the emulated axis position (IRC, as the unit
  reports it on ``COORDAP?``) converted to radians with ctu_crs's own parameters
  (``params_crs97.yaml``: ``hh_irc``; the IRC per degree of ``CRSRobot``), with the position's
  rate of change as the rate reference;
* the gripper: its position servo tracks the emulated gripper's set-point (ADC units, where the
  unit's position controller drives the fingers) converted to an opening with the crs97
  backend's own mapping (``crs97_arm.gripper_adc_to_opening_m``: 48 closed, 1001 open at
  ``gripper_opening_max_m``), and the measured opening between the pads goes back to the
  emulator as the gripper's position sensor (``set_gripper_feedback``): ``APH?`` answers what
  the fingers really do, a cube's width when they stopped on one. A released gripper
  (``RELEASEH:``) keeps its last set-point: ASSUMPTION: the real gripper's drive holds where it
  was when unpowered (the driver releases it only before a new command and after closing fully);
* the cubes: moved by the fingers, the table and each other only (contact and friction, as in
  the mujoco backend): nothing here sets a pose.

``TwinSim`` has MujocoSim's stepping interface, so a :class:`~cube_sorter_robot.mujoco_backend.
SimRunner` runs it on a thread at ``time_scale`` sim seconds per wall second and hands each slice's
``SimSnapshot`` (``moving`` = the unit is busy) to the twin_world_node, which publishes /clock,
sim/world_state and serves sim/write_final_state as the mujoco backend does; /joint_states and
robot/status come from robot_node (crs97 backend), from the driver, as on the real cell.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .crs97_arm import gripper_adc_to_opening_m, gripper_opening_m_to_adc
from .limits import GRIPPER_OPENING_MAX_M
from .mars_emulator import IRC_PER_DEG, ST_BUSY, MarsEmulator, MarsSnapshot, crs97_parameters
from .mujoco_backend import MujocoSim, SimSnapshot
from .scene import Scene


def _hh_irc() -> np.ndarray:
    return np.asarray(crs97_parameters()["hh_irc"], dtype=float)


def irc_to_rad(q_irc) -> np.ndarray:
    """Axis positions A..F [IRC] as joint angles [rad] (``CRSRobot._irc_to_joint_values``)."""
    return np.deg2rad((np.asarray(q_irc, dtype=float) - _HH_IRC) / IRC_PER_DEG)


def rad_to_irc(q_rad) -> np.ndarray:
    """Joint angles [rad] as axis positions [IRC], not rounded (``_joint_values_to_irc`` rounds)."""
    return np.rad2deg(np.asarray(q_rad, dtype=float)) * IRC_PER_DEG + _HH_IRC


_HH_IRC = _hh_irc()


class TwinSim:
    """A MujocoSim whose servos follow a MarsEmulator stepped on the physics clock.

    Args:
        scene: the world (cubes, boxes, camera), as for the mujoco backend.
        gripper_opening_max_m: the opening [m] at ADC 1001 (the crs97 backend's value).
        emulator_kwargs: passed to MarsEmulator (not ``time_scale``, ``external_clock``,
            ``initial_q_irc``, ``initial_gripper_adc``: the world's initial state sets those).
    """

    def __init__(self, scene: Scene, gripper_opening_max_m: float = GRIPPER_OPENING_MAX_M, **emulator_kwargs):
        if not (math.isfinite(gripper_opening_max_m) and gripper_opening_max_m > 0):
            raise ValueError(f"gripper_opening_max_m must be > 0, got {gripper_opening_max_m!r}")
        self.world = MujocoSim(scene)
        self.scene = scene
        self.model, self.data = self.world.model, self.world.data
        self._opening_max_m = float(gripper_opening_max_m)
        self._q_ref = self.world.index.arm_q(self.data)
        # the unit powers up where the arm stands (its encoders' counts), fingers as they are
        self.emulator = MarsEmulator(external_clock=True, initial_q_irc=rad_to_irc(self._q_ref),
                                     initial_gripper_adc=self._measured_adc(), **emulator_kwargs)
        self.last_unit: MarsSnapshot = self.emulator.snapshot()

    @property
    def tty_path(self) -> str:
        """The pty the driver opens (robot_node's ``tty_dev``)."""
        return self.emulator.tty_path

    @property
    def time_s(self) -> float:
        return self.world.time_s

    @property
    def timestep_s(self) -> float:
        return self.world.timestep_s

    def _measured_adc(self) -> float:
        opening = self.world.index.gripper_opening(self.data)
        return gripper_opening_m_to_adc(opening, self._opening_max_m)

    def step(self, n_steps: int) -> None:
        dt = self.timestep_s
        for _ in range(n_steps):
            unit = self.emulator.advance(dt)
            q_ref = irc_to_rad(unit.q_irc)
            dq_ref = (q_ref - self._q_ref) / dt
            self._q_ref = q_ref
            opening = gripper_adc_to_opening_m(unit.gripper_setpoint_adc, self._opening_max_m)
            self.world.step_servo(q_ref, dq_ref, min(max(opening, 0.0), self._opening_max_m))
            self.emulator.set_gripper_feedback(self._measured_adc())
            self.last_unit = unit

    @property
    def moving(self) -> bool:
        """The emulated unit runs a motion (its status word's busy bit)."""
        return bool(self.last_unit.status_word & ST_BUSY)

    def snapshot(self) -> SimSnapshot:
        return dataclasses.replace(self.world.snapshot(), moving=self.moving)

    def final_state(self, scene_name: str = "") -> dict:
        return self.world.final_state(scene_name)

    def close(self) -> None:
        self.emulator.close()
