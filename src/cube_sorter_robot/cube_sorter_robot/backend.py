"""What robot_node needs from an arm, simulated or real (no rclpy).

A backend executes validated ``Trajectory`` objects without blocking its caller, drives the
gripper, reports where the joints are, and halts at once on ``halt()``. Errors of the arm or its
controller are reported through ``take_error()``, never raised out of a worker thread.
"""
from __future__ import annotations

import abc

import numpy as np

from .limits import GRIPPER_OPENING_MAX_M
from .trajectory import JOINT_NAMES, Trajectory


class BackendError(RuntimeError):
    """The backend cannot start or cannot do what was asked (the message says why)."""


class RobotBackend(abc.ABC):
    """The interface robot_node drives; one implementation per kind of arm."""

    name: str = "abstract"
    joint_names = JOINT_NAMES
    #: largest gripper opening [m] the backend accepts
    gripper_max_opening_m: float = GRIPPER_OPENING_MAX_M

    @abc.abstractmethod
    def joint_positions(self) -> np.ndarray:
        """Measured joint positions [rad], shape (6,), in JOINT_NAMES order."""

    def commanded_positions(self) -> np.ndarray:
        """Where the controller holds the arm when idle [rad]; a new trajectory starts here."""
        return self.joint_positions()

    def joint_velocities(self) -> np.ndarray:
        """Measured joint velocities [rad/s]; zeros where the arm cannot tell."""
        return np.zeros(6)

    @abc.abstractmethod
    def execute(self, trajectory: Trajectory) -> None:
        """Start following ``trajectory`` (already validated); return at once."""

    @abc.abstractmethod
    def is_moving(self) -> bool:
        """True while a trajectory runs."""

    @abc.abstractmethod
    def halt(self) -> None:
        """Stop all motion at once and hold the current position (e-stop)."""

    @abc.abstractmethod
    def set_gripper(self, opening_m: float, max_force_n: float = 0.0) -> None:
        """Command the distance between the finger pads [m]; return at once."""

    @abc.abstractmethod
    def gripper_opening(self) -> float:
        """Measured (or last commanded, where the arm cannot measure) opening [m]."""

    def gripper_target(self) -> float:
        return self.gripper_opening()

    def take_error(self) -> str | None:
        """The last controller error since the previous call, or None."""
        return None

    def reset(self) -> str:
        """Clear a controller error after an e-stop or a failure; returns what was done."""
        return "nothing to reset"

    def close(self) -> None:
        """Release the hardware or the simulation."""
