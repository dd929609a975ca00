"""The real CRS97 behind robot_node's RobotBackend interface (no rclpy).

Wraps ``Crs97Arm`` (the ctu_crs driver on a worker thread), which runs one job at a time
(initialise, trajectory, gripper, reset). robot_node, like the mujoco backend, takes a gripper
command while a trajectory runs and the other way round (the coordinator opens the fingers and
moves home at once): such a command waits here in a queue and a dispatcher thread starts it when
the running job ends, in the order the commands came (a newer gripper command replaces one that
still waits). A trajectory that waits counts as moving. Every controller failure becomes an
error that ``take_error`` reports once, and empties the queue; ``halt`` empties it too; ``reset``
clears the error on the controller.
"""
from __future__ import annotations

import collections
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
        self._pending = ""
        self._gripper_target = self.gripper_max_opening_m
        self._last_q = self.hw.joint_positions()
        self._queue: collections.deque = collections.deque()  # (kind, argument) waiting for the arm
        self._queued = threading.Condition(self._lock)
        self._closed = False
        self._dispatcher = threading.Thread(target=self._dispatch, name="crs97-dispatch", daemon=True)
        self._dispatcher.start()

    def joint_positions(self) -> np.ndarray:
        try:
            self._last_q = self.hw.joint_positions()
        except RuntimeError:
            pass  # the status reports the failure; keep the last reading
        return self._last_q.copy()

    # -- the queue -----------------------------------------------------------------------------
    def _enqueue(self, kind: str, argument) -> None:
        with self._queued:
            if kind == "gripper":  # the newest gripper command wins over one still waiting
                self._queue = collections.deque(item for item in self._queue if item[0] != "gripper")
            self._queue.append((kind, argument))
            self._queued.notify_all()

    def _dispatch(self) -> None:
        while True:
            with self._queued:
                while not self._queue and not self._closed:
                    self._queued.wait()
                if self._closed:
                    return
                item = self._queue[0]
            self.hw.wait()  # the running job (if any) ends
            with self._queued:
                if not self._queue or self._queue[0] is not item:
                    continue  # halted or replaced meanwhile
            kind, argument = item
            try:
                if kind == "trajectory":
                    self.hw.start(argument)
                else:
                    self.hw.gripper(argument, wait=False)
            except (ValueError, RuntimeError) as exc:
                with self._queued:
                    self._pending = f"{kind} command not started: {exc}"
                    self._queue.clear()
                continue
            with self._queued:  # taken off only now: until the arm's status says moving, the
                if self._queue and self._queue[0] is item:  # queue does (is_moving)
                    self._queue.popleft()

    def execute(self, trajectory: Trajectory) -> None:
        points = [(float(t), q) for t, q in zip(trajectory.times_s[1:], trajectory.q_rad[1:])]
        self._enqueue("trajectory", points)

    def is_moving(self) -> bool:
        with self._queued:
            if any(kind == "trajectory" for kind, _ in self._queue):
                return True
        s = self.hw.status()
        return s.state == "moving" and s.activity == "trajectory"

    def busy(self) -> bool:
        with self._queued:
            if self._queue:
                return True
        return self.hw.status().state == "moving"

    def halt(self) -> None:
        with self._queued:
            self._queue.clear()
        self.hw.stop()

    def set_gripper(self, opening_m: float, max_force_n: float = 0.0) -> None:
        self._gripper_target = float(opening_m)
        self._enqueue("gripper", float(opening_m))

    def gripper_opening(self) -> float:
        """The measured opening (the gripper's ADC as metres); the target before any reading."""
        measured = self.hw.gripper_opening_m()
        return self._gripper_target if measured is None else measured

    def gripper_target(self) -> float:
        return self._gripper_target

    def take_error(self) -> str | None:
        with self._queued:
            pending, self._pending = self._pending, ""
        if pending:
            return pending
        s = self.hw.status()
        if s.state == "error" and s.message != self._reported:
            self._reported = s.message
            with self._queued:
                self._queue.clear()
            return s.message
        if s.state != "error":
            self._reported = ""
        return None

    def reset(self) -> str:
        with self._queued:
            self._queue.clear()
        status = self.hw.reset(timeout_s=30.0)
        self._reported = ""
        return status.message

    def close(self) -> None:
        with self._queued:
            self._closed = True
            self._queue.clear()
            self._queued.notify_all()
        self.hw.close()
        self._dispatcher.join(timeout=5.0)
