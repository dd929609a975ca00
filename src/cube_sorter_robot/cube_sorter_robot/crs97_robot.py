"""The real CRS97 behind robot_node's RobotBackend interface (no rclpy).

Wraps ``Crs97Arm`` (the ctu_crs driver on a worker thread): one job at a time (initialise,
trajectory, gripper, reset); every controller failure becomes an error that ``take_error``
reports once; ``reset`` clears it on the controller.
"""
from __future__ import annotations

import threading

import numpy as np

from .backend import BackendError, RobotBackend
from .crs97_arm import Crs97Arm
from .trajectory import Trajectory


class Crs97RobotBackend(RobotBackend):
    name = "crs97"

    def __init__(self, tty_dev: str, home: bool = True, init_timeout_s: float = 300.0, **arm_kwargs):
        self.hw = Crs97Arm(tty_dev, **arm_kwargs)
        self.gripper_max_opening_m = self.hw.gripper_opening_max_m
        status = self.hw.initialize(home=home, timeout_s=init_timeout_s)
        if status.state != "idle" or not status.initialized:
            self.hw.close()
            raise BackendError(f"the CRS97 on {tty_dev} did not initialise: {status.message}")
        self._lock = threading.Lock()
        self._reported = ""
        self._gripper_target = self.gripper_max_opening_m
        self._last_q = self.hw.joint_positions()

    def joint_positions(self) -> np.ndarray:
        try:
            self._last_q = self.hw.joint_positions()
        except RuntimeError:
            pass  # the status reports the failure; keep the last reading
        return self._last_q.copy()

    def execute(self, trajectory: Trajectory) -> None:
        points = [(float(t), q) for t, q in zip(trajectory.times_s[1:], trajectory.q_rad[1:])]
        try:
            self.hw.start(points)
        except (ValueError, RuntimeError) as exc:
            with self._lock:
                self._pending = f"trajectory not started: {exc}"

    def is_moving(self) -> bool:
        s = self.hw.status()
        return s.state == "moving" and s.activity == "trajectory"

    def busy(self) -> bool:
        return self.hw.status().state == "moving"

    def halt(self) -> None:
        self.hw.stop()

    def set_gripper(self, opening_m: float, max_force_n: float = 0.0) -> None:
        self._gripper_target = float(opening_m)
        try:
            self.hw.gripper(opening_m, wait=False)
        except (ValueError, RuntimeError) as exc:
            with self._lock:
                self._pending = f"gripper command not started: {exc}"

    def gripper_opening(self) -> float:
        return self._gripper_target  # the driver does not report the finger distance in metres

    def take_error(self) -> str | None:
        with self._lock:
            pending = getattr(self, "_pending", "")
            self._pending = ""
        if pending:
            return pending
        s = self.hw.status()
        if s.state == "error" and s.message != self._reported:
            self._reported = s.message
            return s.message
        if s.state != "error":
            self._reported = ""
        return None

    def reset(self) -> str:
        status = self.hw.reset(timeout_s=30.0)
        self._reported = ""
        return status.message

    def close(self) -> None:
        self.hw.close()
