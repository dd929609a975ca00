"""The real CRS97 arm (CRS A465 on a MARS 8 control unit) through ``ctu_crs``, on a worker thread. No ROS.

:class:`Crs97Arm` wraps ``ctu_crs.CRS97(tty_dev=...)`` (1.0.6) behind the small interface a
robot node needs: initialise (hard and soft home, as ``CRS97.initialize`` does them), read the
joints, run a joint trajectory, move the gripper, stop at once. Every job that talks to the
controller for longer than one query runs on the object's worker thread, so a node calls
:meth:`~Crs97Arm.start` and polls :meth:`~Crs97Arm.status` (``"idle"``, ``"moving"``,
``"error"`` and a message); the blocking forms (:meth:`~Crs97Arm.initialize`,
:meth:`~Crs97Arm.execute`, :meth:`~Crs97Arm.gripper`) submit the same job and wait.
Whatever goes wrong in a job (the controller's ``FAIL!``, an error bit in its status word, a
time-out, a driver assertion, a serial exception) ends the job with status ``"error"`` and the
message; no exception leaves the worker thread. Bad input (a point outside the joint limits,
NaN, a malformed trajectory, an opening outside the gripper's range) raises ``ValueError`` in
the caller before anything is sent.

Trajectories
    ``points`` is a list of ``(t_s, q_rad)``: time from the start of the trajectory [s] and six
    joint positions [rad] in ``ctu_crs`` order. Each point becomes one coordinated move of the
    MARS unit, all streamed at once into the unit's queue (the driver throttles when it is
    full), then :class:`Crs97Arm` polls the driver's in-motion state until the arm stops, confirms
    with the unit's ready handshake (``R:`` -> ``R!``, not ``FAIL!``) and checks that the arm
    ended within ``target_tolerance_irc`` of the last point. ``timing="point_times"`` (default)
    sends ``COORDMVT`` with each segment's duration, so the arm moves no faster than planned
    (and no faster than the unit's speed limits); ``timing="fastest"`` uses
    ``CRS97.move_to_q`` (``COORDMV``), which ignores the times and moves as fast as the unit's
    speed limits allow. The unit stops at every waypoint in the emulator; the real unit may
    blend them (``COORDISCONT:5``).

Stop
    :meth:`~Crs97Arm.stop` sends the unit's ``STOP:`` at once from the calling thread (the
    command ``CRS97.initialize`` itself sends to halt every axis and empty the coordinated
    queue), then the worker abandons its job: its next read or write to the unit raises
    internally, so no further move of that job can be sent after the ``STOP:``. The arm keeps
    its servos on and holds where it halted (``CRS97.release()`` would engage the brakes and let
    the arm sag: the driver's README warns of it, so it is not used as a stop).

Gripper (``ctu_crs.gripper.Gripper``, axis H, position control on a 10-bit ADC value)
    The driver's range is ``bounds = [1001, 48]`` (``params_crs97.yaml``): ``control_position_
    relative(0)`` goes to 1001, ``(1)`` to 48; user code of the CRS arms opens with large values
    and closes with small ones, so 1001 is open and 48 closed. The mapping from an opening [m]
    is linear: ``adc = 48 + (1001 - 48) * opening_m / gripper_opening_max_m``, rounded, with
    ``gripper_opening_max_m`` = ``limits.GRIPPER_OPENING_MAX_M`` (0.08 m) by default (the
    MuJoCo gripper's largest opening, so the two backends take the same commands). ASSUMPTION:
    the real gripper's stroke in metres and the linearity of its position sensor are not known
    here; measure the opening at 48 and 1001 and pass ``gripper_opening_max_m`` (and check that
    48 is about 0 m). ``control_position(48)`` waits for the gripper and then releases it
    (unpowers the motor), as the driver does. The opening is measured, not assumed: while the
    gripper moves the worker polls ``APH?`` (its ADC) with the unit's status word (``ST?``, busy
    bit; the arm stands still during a gripper job) until the unit is ready, then waits with
    the driver's ``wait_for_motion_stop``; :meth:`~Crs97Arm.gripper_opening_m` reports the
    latest reading (fingers stopped by a cube read the cube's width, not the command).

Workarounds of driver behaviour (``ctu_crs`` 1.0.6, ``ctu_mars_control_unit`` 0.1.3)
    - The driver waits for every answer for ever (``read_response`` with a 10 ms serial time-out
      inside ``while True`` loops): an unresponsive unit or a joint that never stops hangs it.
      :class:`Crs97Arm` replaces the ``read_response`` and ``send_cmd`` of its ``MarsControlUnit``
      instance with guarded versions: a read that returns nothing after the job's deadline
      raises :class:`Crs97Timeout`; a read or write of a job that :meth:`stop` abandoned raises
      :class:`Crs97Aborted`. Before it constructs ``CRS97`` (whose constructor already waits for
      the unit), it probes the line with a ``STAMP`` of its own and a deadline.
    - ``CRSRobot.wait_for_motion_stop`` drops the result of ``wait_ready``, so a ``FAIL!`` there
      passes unnoticed; :class:`Crs97Arm` calls ``MarsControlUnit.wait_ready`` and checks it.
    - ``move_to_q`` and ``initialize`` check with ``assert`` (gone under ``python -O``); the
      limits are checked here, before sending.
    - The driver is not thread-safe; every call goes through one lock.
    - ``Gripper.wait_for_motion_stop`` reads each ``APH?`` answer with one 10 ms read and cuts
      the number out with ``response.find("\\r\\n")``, which is always -1 there
      (``read_response`` already turned ``"\\r\\n"`` into ``"\\n"``): an answer late by one
      poll arrives with the next in one read (``"827\\nAPH=827"``) or cut in two (``"APH=8"``),
      and ``float`` raises. :class:`Crs97Arm` replaces the method on its ``Gripper`` instance
      (``control_position`` calls it too) with the same protocol, ``RH:`` until ``RH!`` or
      ``FAIL!``, then ``APH?`` until two readings differ by less than the driver's
      ``gripper_poll_diff``, then its ``gripper_poll_time`` pause, each answer read whole with
      ``MarsControlUnit.query``.
    Private driver members used: ``CRS97._mars`` (the unit, for ``coordmv(min_time=...)``,
    ``wait_ready``, ``query``, ``sync_cmd_fifo`` and the guards), ``_joint_values_to_irc``,
    ``_deg_to_irc``, ``_default_speed_irc256_per_ms``, ``_default_acceleration_irc_per_ms``
    (for time-out estimates), ``Gripper._axis`` (for ``APH?``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from typing import Callable, Final, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .limits import GRIPPER_OPENING_MAX_M
from .trajectory import TrajectoryError, TrajectoryPoint, check_points

STATES: Final[tuple[str, ...]] = ("idle", "moving", "error")
TIMINGS: Final[tuple[str, ...]] = ("point_times", "fastest")

#: Gripper ADC values of ``params_crs97.yaml`` (``gripper.bounds``): open, closed.
GRIPPER_OPEN_ADC: Final[int] = 1001
GRIPPER_CLOSED_ADC: Final[int] = 48


def gripper_adc_to_opening_m(adc: float, opening_max_m: float = GRIPPER_OPENING_MAX_M) -> float:
    """A gripper ADC value as the opening [m] (linear, 48 -> 0, 1001 -> ``opening_max_m``;
    unclamped). The one mapping of the driver's values to metres, for the arm and its twin."""
    return (float(adc) - GRIPPER_CLOSED_ADC) / (GRIPPER_OPEN_ADC - GRIPPER_CLOSED_ADC) * opening_max_m


def gripper_opening_m_to_adc(opening_m: float, opening_max_m: float = GRIPPER_OPENING_MAX_M) -> float:
    """An opening [m] as the gripper's ADC value (the inverse of gripper_adc_to_opening_m; not
    rounded, not clamped)."""
    return GRIPPER_CLOSED_ADC + (GRIPPER_OPEN_ADC - GRIPPER_CLOSED_ADC) * float(opening_m) / opening_max_m


class Crs97Error(RuntimeError):
    """A failure :class:`Crs97Arm` detected itself (not an exception of the driver)."""


class Crs97Timeout(Crs97Error):
    """The control unit did not answer, or the arm did not stop, in time."""


class Crs97Aborted(Crs97Error):
    """The job was abandoned by :meth:`Crs97Arm.stop`."""


@dataclasses.dataclass(frozen=True)
class Crs97Status:
    """What :class:`Crs97Arm` is doing.

    Attributes:
        state: ``"idle"``, ``"moving"`` (a job runs: initialise, trajectory, gripper, reset)
            or ``"error"`` (the last job failed; :meth:`Crs97Arm.reset` clears it).
        message: what happened last, in words (the error's text in state ``"error"``).
        activity: the job running or last run: ``""``, ``"initialize"``, ``"trajectory"``,
            ``"gripper"``, ``"reset"``.
        trajectory_id: id of the last trajectory started (from 1), None before the first.
        trajectory_finished: True when that trajectory ended at its last point.
        initialized: True once the arm is initialised (and homed, when asked).
    """

    state: str = "idle"
    message: str = "not initialised"
    activity: str = ""
    trajectory_id: int | None = None
    trajectory_finished: bool = False
    initialized: bool = False


def _default_robot_factory(tty_dev: str, baudrate: int):
    from ctu_crs import CRS97

    return CRS97(tty_dev=tty_dev, baudrate=baudrate)


def _offline_robot():
    from ctu_crs import CRS97

    return CRS97(tty_dev=None)  # opens no serial line: limits and unit conversions only


class Crs97Arm:
    """The real CRS97 arm behind a worker thread.

    Args:
        tty_dev: serial device of the MARS unit (``/dev/mars`` at CTU; a pty path with
            :class:`~cube_sorter_robot.mars_emulator.MarsEmulator`).
        baudrate: serial speed [Bd].
        timing: ``"point_times"`` or ``"fastest"`` (see the module docstring).
        expected_speedup: how much faster than real time the arm is expected to move: 1 for
            the real arm, the emulator's ``time_scale`` in tests. Divides every time-out that
            scales with motion (homing, trajectories, gripper).
        io_timeout_s: longest wait for an answer to one query [s].
        homing_timeout_s: longest ``initialize`` with homing, in real-arm seconds [s].
        motion_timeout_factor: a trajectory may take this many times its expected duration...
        motion_timeout_margin_s: ...plus this much [s] before it is a time-out.
        gripper_timeout_s: longest gripper motion, in real-arm seconds [s].
        poll_period_s: period of the in-motion polling [s].
        target_tolerance_irc: how far [IRC counts] from the last point the arm may end.
        gripper_opening_max_m: opening [m] at the driver's open value (ADC 1001).
        robot_factory: ``f(tty_dev, baudrate) -> CRSRobot``; default ``ctu_crs.CRS97``.
    """

    def __init__(
        self,
        tty_dev: str = "/dev/mars",
        *,
        baudrate: int = 19200,
        timing: str = "point_times",
        expected_speedup: float = 1.0,
        io_timeout_s: float = 2.0,
        homing_timeout_s: float = 180.0,
        motion_timeout_factor: float = 1.5,
        motion_timeout_margin_s: float = 5.0,
        gripper_timeout_s: float = 15.0,
        poll_period_s: float = 0.02,
        target_tolerance_irc: float = 2.0,
        gripper_opening_max_m: float = GRIPPER_OPENING_MAX_M,
        robot_factory: Callable | None = None,
    ) -> None:
        if not isinstance(tty_dev, str) or not tty_dev:
            raise ValueError(f"tty_dev must be a device path, got {tty_dev!r}")
        if timing not in TIMINGS:
            raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")
        for name, value in (
            ("expected_speedup", expected_speedup),
            ("io_timeout_s", io_timeout_s),
            ("homing_timeout_s", homing_timeout_s),
            ("motion_timeout_factor", motion_timeout_factor),
            ("gripper_timeout_s", gripper_timeout_s),
            ("poll_period_s", poll_period_s),
            ("target_tolerance_irc", target_tolerance_irc),
            ("gripper_opening_max_m", gripper_opening_max_m),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(motion_timeout_margin_s) and motion_timeout_margin_s >= 0):
            raise ValueError(f"motion_timeout_margin_s must be >= 0, got {motion_timeout_margin_s!r}")

        self._tty_dev = tty_dev
        self._baudrate = int(baudrate)
        self._timing = timing
        self._speedup = float(expected_speedup)
        self._io_timeout_s = float(io_timeout_s)
        self._homing_timeout_s = float(homing_timeout_s)
        self._motion_factor = float(motion_timeout_factor)
        self._motion_margin_s = float(motion_timeout_margin_s)
        self._gripper_timeout_s = float(gripper_timeout_s)
        self._poll_period_s = float(poll_period_s)
        self._gripper_opening_max_m = float(gripper_opening_max_m)
        self._robot_factory = robot_factory or _default_robot_factory

        offline = _offline_robot()
        self._offline = offline
        self._q_min_rad = np.asarray(offline.q_min, dtype=float).copy()
        self._q_max_rad = np.asarray(offline.q_max, dtype=float).copy()
        irc_per_rad = np.abs(np.asarray(offline._deg_to_irc, dtype=float)) * 180.0 / math.pi
        self._tolerance_rad = float(target_tolerance_irc) / irc_per_rad
        self._speed_irc_per_s = np.asarray(offline._default_speed_irc256_per_ms, float) * 1000.0 / 256.0
        self._accel_irc_per_s2 = np.asarray(offline._default_acceleration_irc_per_ms, float) * 1e6 / 256.0

        self._robot = None
        self._raw_send: Callable[[str], None] | None = None
        self._io_lock = threading.Lock()  # one driver transaction at a time
        self._write_lock = threading.Lock()  # one write at a time; stop() writes past the io lock
        self._local = threading.local()  # per-thread deadline of the current driver call

        self._cond = threading.Condition()
        self._status = Crs97Status()
        self._busy = False
        self._job: tuple[str, Callable[[], str], int] | None = None
        self._stop_generation = 0
        self._job_generation = 0
        self._trajectory_count = 0
        self._q_cache_rad: np.ndarray | None = None
        self._gripper_adc_cache: float | None = None
        self._gripper_read_s = -math.inf  # monotonic time of the last gripper reading
        self._closed = False
        self._worker = threading.Thread(target=self._work, name="crs97-arm", daemon=True)
        self._worker.start()

    # ------------------------------------------------------------------ properties
    @property
    def q_min_rad(self) -> np.ndarray:
        """Lower joint limits [rad], shape (6,) (``ctu_crs`` ``q_min``)."""
        return self._q_min_rad.copy()

    @property
    def q_max_rad(self) -> np.ndarray:
        """Upper joint limits [rad], shape (6,) (``ctu_crs`` ``q_max``)."""
        return self._q_max_rad.copy()

    @property
    def gripper_opening_max_m(self) -> float:
        """Opening [m] at the driver's open value."""
        return self._gripper_opening_max_m

    def status(self) -> Crs97Status:
        """The current status (immutable copy)."""
        with self._cond:
            return self._status

    # ------------------------------------------------------------------ gripper mapping
    def opening_m_to_gripper_adc(self, opening_m: float) -> int:
        """Gripper opening [m], 0..``gripper_opening_max_m``, as the driver's ADC value 48..1001."""
        if not (isinstance(opening_m, (int, float)) and math.isfinite(opening_m)):
            raise ValueError(f"gripper opening must be a finite number of metres, got {opening_m!r}")
        if not 0.0 <= opening_m <= self._gripper_opening_max_m:
            raise ValueError(
                f"gripper opening {opening_m} m is outside [0, {self._gripper_opening_max_m}] m"
            )
        return int(round(gripper_opening_m_to_adc(opening_m, self._gripper_opening_max_m)))

    def gripper_adc_to_opening_m(self, adc: float) -> float:
        """The driver's gripper ADC value as an opening [m] (the inverse mapping, unclamped)."""
        return gripper_adc_to_opening_m(adc, self._gripper_opening_max_m)

    # ------------------------------------------------------------------ jobs
    def probe(self) -> str | None:
        """Whether a MARS unit answers on the line: a ``STAMP`` handshake within ``io_timeout_s``,
        under the io lock, before any connection (nothing is set, nothing moves; a pre-flight
        check). None when it answers, else why not."""
        try:
            with self._io_lock:
                self._probe()
        except Exception as exc:  # noqa: BLE001 (a serial error of any kind is the answer)
            return _describe(exc)
        return None

    def start_initialize(self, home: bool = True) -> None:
        """Start connecting and initialising on the worker (non-blocking); see :meth:`initialize`."""
        self._submit("initialize", lambda: self._do_initialize(bool(home)), "initialising")

    def initialize(self, home: bool = True, timeout_s: float | None = None) -> Crs97Status:
        """Connect and run ``CRS97.initialize(home)``: reset the motors, set the regulators,
        speeds and accelerations, initialise the gripper, set up coordinated moves and, when
        ``home``, hard home (axes B; A and C; D, E and F) and soft home (``q_home``). Blocks
        until done or ``timeout_s`` [s] passes; returns the status (state ``"error"`` on
        failure, never raises for a controller problem)."""
        self.start_initialize(home)
        return self.wait(timeout_s)

    def start(self, points: Sequence[tuple[float, ArrayLike]]) -> int:
        """Start driving the arm along ``points`` = ``[(t_s, q_rad), ...]`` (non-blocking).

        Returns the trajectory id. Raises ``ValueError`` for a malformed trajectory or a point
        outside the joint limits (nothing is sent), ``RuntimeError`` when not initialised, busy
        or in error (call :meth:`reset`).
        """
        checked = self.validate_trajectory(points)
        with self._cond:
            if not self._status.initialized:
                raise RuntimeError("the arm is not initialised: call initialize() first")
            self._trajectory_count += 1
            trajectory_id = self._trajectory_count
        try:
            self._submit(
                "trajectory",
                lambda: self._do_trajectory(checked, trajectory_id),
                f"trajectory {trajectory_id} running",
                trajectory_id=trajectory_id,
            )
        except RuntimeError:
            with self._cond:
                if self._trajectory_count == trajectory_id:
                    self._trajectory_count -= 1
            raise
        return trajectory_id

    def execute(self, points: Sequence[tuple[float, ArrayLike]], timeout_s: float | None = None) -> Crs97Status:
        """:meth:`start` the trajectory and wait until it ends (or ``timeout_s`` [s] passes)."""
        self.start(points)
        return self.wait(timeout_s)

    def gripper(self, opening_m: float, wait: bool = True, timeout_s: float | None = None) -> Crs97Status:
        """Move the gripper to ``opening_m`` [m] (0 closed .. ``gripper_opening_max_m``) with
        the driver's ``control_position`` and wait for it to settle (``RH:`` and ``APH?``
        polling, ``Gripper.wait_for_motion_stop``). With ``wait`` False, returns at once."""
        adc = self.opening_m_to_gripper_adc(opening_m)
        with self._cond:
            if not self._status.initialized:
                raise RuntimeError("the arm is not initialised: call initialize() first")
        self._submit("gripper", lambda: self._do_gripper(adc, float(opening_m)), f"gripper to {opening_m:.4f} m")
        return self.wait(timeout_s) if wait else self.status()

    def reset(self, timeout_s: float | None = None) -> Crs97Status:
        """Clear an error: ``CRS97.reset_motors()`` (``PURGE:``), resynchronise, check the
        unit's status word. Blocks; returns the status."""
        with self._cond:
            if self._busy:
                raise RuntimeError(f"busy ({self._status.activity}): stop() first")
        self._submit("reset", self._do_reset, "resetting")
        return self.wait(timeout_s)

    def wait(self, timeout_s: float | None = None) -> Crs97Status:
        """Block until no job runs (or ``timeout_s`` [s] passes); return the status."""
        deadline = None if timeout_s is None else time.monotonic() + float(timeout_s)
        with self._cond:
            while self._busy:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    break
                self._cond.wait(remaining)
            return self._status

    def stop(self) -> None:
        """Halt the arm at once (``STOP:``) and abandon the running job, if any. Never raises
        for a controller problem (a failed write becomes the error status)."""
        with self._cond:
            self._stop_generation += 1
        send = self._raw_send
        if send is None:
            return
        try:
            with self._write_lock:
                send("STOP:\n")
        except Exception as exc:  # noqa: BLE001 - any serial failure becomes the status
            self._set_error(f"stop(): could not send STOP: {_describe(exc)}")

    def joint_positions(self) -> np.ndarray:
        """Joint positions [rad], shape (6,). While a job runs, the worker's latest reading (at
        most ``poll_period_s`` old while the arm moves); otherwise read now (``COORDAP?``).
        Raises ``RuntimeError`` before the first successful connection."""
        with self._cond:
            busy = self._busy
            cached = None if self._q_cache_rad is None else self._q_cache_rad.copy()
        robot = self._robot
        if robot is None:
            raise RuntimeError("not connected: call initialize() first")
        if busy and cached is not None:
            return cached
        if not self._io_lock.acquire(timeout=self._io_timeout_s):
            if cached is not None:
                return cached
            raise Crs97Timeout("the driver is busy and no joint reading exists yet")
        try:
            q = self._guarded(robot.get_q, self._io_timeout_s, "reading the joints (COORDAP?)")
        except Exception as exc:  # noqa: BLE001 - any driver failure becomes the status
            self._set_error(f"reading the joints failed: {_describe(exc)}")
            if cached is not None:
                return cached
            raise Crs97Error(f"reading the joints failed: {_describe(exc)}") from exc
        finally:
            self._io_lock.release()
        q = np.asarray(q, dtype=float)
        with self._cond:
            self._q_cache_rad = q.copy()
        return q

    def gripper_opening_m(self, max_age_s: float = 0.5) -> float | None:
        """The measured gripper opening [m] (``APH?`` as metres), None before the first reading.
        While a job runs, the worker's latest reading; otherwise a reading at most ``max_age_s``
        old (read now when older). A failed read keeps the last reading."""
        with self._cond:
            busy = self._busy
            cached, read_s = self._gripper_adc_cache, self._gripper_read_s
        robot = self._robot
        if robot is not None and not busy and time.monotonic() - read_s > max_age_s \
                and self._io_lock.acquire(timeout=self._io_timeout_s):
            try:
                axis = robot.gripper._axis
                cached = float(self._guarded(lambda: robot._mars.query(f"AP{axis}"), self._io_timeout_s,
                                             f"reading the gripper (AP{axis}?)"))
                self._store_gripper(cached)
            except Exception:  # noqa: BLE001 - a reading is best effort; the jobs report failures
                pass
            finally:
                self._io_lock.release()
        return None if cached is None else self.gripper_adc_to_opening_m(cached)

    def close(self) -> None:
        """Stop any job, end the worker thread, close the serial line. Safe to call twice."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            busy = self._busy
        if busy:
            self.stop()
        with self._cond:
            self._cond.notify_all()
        self._worker.join(timeout=10.0)
        robot, self._robot, self._raw_send = self._robot, None, None
        if robot is not None:
            try:
                robot.close()
            except Exception:  # noqa: BLE001 - closing a dead line must not raise
                pass

    def __enter__(self) -> "Crs97Arm":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # ------------------------------------------------------------------ validation
    def validate_trajectory(self, points: Sequence[tuple[float, ArrayLike]]) -> list[tuple[float, np.ndarray]]:
        """Check ``points`` and return them as ``[(t_s, q_rad ndarray(6,))]``.

        Raises ``TrajectoryError`` (a ``ValueError``) naming the point: a point that is not
        (t, q), or what ``trajectory.check_points`` refuses for every arm (empty list, a time
        that is negative, not finite or not increasing, a q that is not 6 finite numbers or
        outside ``[q_min_rad, q_max_rad]``, with no slack: the driver asserts the same).
        """
        as_points = []
        for i, point in enumerate(() if points is None else points):
            try:
                t_s, q = point
            except (TypeError, ValueError):
                raise TrajectoryError(f"point {i} must be (t_s, q_rad), got {point!r}") from None
            as_points.append(TrajectoryPoint(t_s, q))
        checked = check_points(as_points, self._q_min_rad, self._q_max_rad, slack_rad=0.0)
        return [(p.time_s, p.positions_rad) for p in checked]

    # ------------------------------------------------------------------ worker
    def _submit(self, activity: str, job: Callable[[], str], message: str, trajectory_id: int | None = None) -> None:
        with self._cond:
            if self._closed:
                raise RuntimeError("this Crs97Arm is closed")
            if self._busy:
                raise RuntimeError(f"busy ({self._status.activity}): wait, or stop() first")
            if self._status.state == "error" and activity not in ("reset", "initialize"):
                raise RuntimeError(f"in error ({self._status.message}): call reset() first")
            changes = dict(state="moving", activity=activity, message=message)
            if trajectory_id is not None:
                changes.update(trajectory_id=trajectory_id, trajectory_finished=False)
            self._status = dataclasses.replace(self._status, **changes)
            self._busy = True
            self._job = (activity, job, self._stop_generation)
            self._cond.notify_all()

    def _work(self) -> None:
        while True:
            with self._cond:
                while self._job is None and not self._closed:
                    self._cond.wait()
                if self._job is None:
                    return
                activity, job, generation = self._job
                self._job = None
                self._job_generation = generation
            try:
                message = job()
                final = dict(state="idle", message=message)
                if activity == "trajectory":
                    final["trajectory_finished"] = True
            except Crs97Aborted:
                self._recover(halt=False)
                final = dict(state="idle", message=f"{activity} stopped by stop()")
                if activity == "initialize":
                    final = dict(state="error", message="initialize interrupted by stop()")
            except Exception as exc:  # noqa: BLE001 - the worker reports every failure as status
                self._recover(halt=activity in ("trajectory", "gripper"))
                final = dict(state="error", message=f"{activity} failed: {_describe(exc)}")
            with self._cond:
                self._status = dataclasses.replace(self._status, **final)
                self._busy = False
                self._cond.notify_all()

    def _check_abort(self) -> None:
        """Raise :class:`Crs97Aborted` on the worker when stop() came after its job started."""
        if threading.current_thread() is self._worker and self._job_generation != self._stop_generation:
            raise Crs97Aborted("stopped")

    def _guarded(self, fn: Callable, budget_s: float, what: str):
        """Call a driver function with a deadline for the answers it waits for."""
        self._local.deadline = time.monotonic() + budget_s
        self._local.what = what
        self._local.budget_s = budget_s
        try:
            return fn()
        finally:
            self._local.deadline = None

    def _call(self, fn: Callable, budget_s: float, what: str):
        """A driver call from the worker: under the io lock, with a deadline."""
        with self._io_lock:
            return self._guarded(fn, budget_s, what)

    def _install_guards(self, mars) -> None:
        """Replace the unit's read/write functions on this instance by guarded ones."""
        read = mars.read_response
        send = mars.send_cmd

        def guarded_read(maxbytes: int = 1024, decode: bool = True):
            self._check_abort()
            response = read(maxbytes, decode)
            if not response:
                deadline = getattr(self._local, "deadline", None)
                if deadline is not None and time.monotonic() > deadline:
                    raise Crs97Timeout(
                        f"no answer from the MARS unit within {self._local.budget_s:.2f} s "
                        f"({self._local.what})"
                    )
            return response

        def guarded_send(cmd: str) -> None:
            with self._write_lock:
                self._check_abort()
                send(cmd)

        mars.read_response = guarded_read
        mars.send_cmd = guarded_send
        self._raw_send = send

    def _install_gripper_wait(self, robot) -> None:
        """``robot.gripper.wait_for_motion_stop`` that parses whole answers (module docstring)."""
        gripper, mars = robot.gripper, robot._mars

        def wait_for_motion_stop() -> bool:
            axis = gripper._axis
            mars.send_cmd(f"\nR{axis}:\n")
            buf = "\n"
            while f"R{axis}!" not in buf:
                response = mars.read_response()
                if response is None:
                    return False
                buf += response
                if "\nFAIL!" in buf:
                    return False
            last = math.inf
            while True:
                position = float(mars.query(f"AP{axis}"))
                self._store_gripper(position)
                if abs(last - position) < gripper.gripper_poll_diff:
                    break
                last = position
            time.sleep(gripper.gripper_poll_time)
            return True

        gripper.wait_for_motion_stop = wait_for_motion_stop

    def _recover(self, halt: bool) -> None:
        """After a failed or stopped job: halt the arm if asked, then drain stale answers
        (``sync_cmd_fifo``: ``STAMP`` round trip). Failures here only log into the status."""
        robot = self._robot
        if robot is None:
            return
        with self._cond:
            self._job_generation = self._stop_generation  # the recovery itself is not aborted
        try:
            if halt and self._raw_send is not None:
                with self._write_lock:
                    self._raw_send("STOP:\n")
            self._call(robot._mars.sync_cmd_fifo, self._io_timeout_s, "resynchronising (STAMP)")
        except Exception:  # noqa: BLE001 - the job's own error is what the status reports
            pass

    def _set_error(self, message: str) -> None:
        with self._cond:
            if not self._busy:
                self._status = dataclasses.replace(self._status, state="error", message=message)

    def _store_q(self, q_rad: np.ndarray) -> None:
        with self._cond:
            self._q_cache_rad = np.asarray(q_rad, dtype=float).copy()

    def _store_gripper(self, adc: float) -> None:
        with self._cond:
            self._gripper_adc_cache = float(adc)
            self._gripper_read_s = time.monotonic()

    def _read_gripper_adc(self) -> float:
        """``APx?`` of the gripper axis on the worker, stored as the latest reading."""
        robot = self._robot
        axis = robot.gripper._axis
        adc = float(self._call(lambda: robot._mars.query(f"AP{axis}"), self._io_timeout_s, f"AP{axis}?"))
        self._store_gripper(adc)
        return adc

    # ------------------------------------------------------------------ job bodies
    def _probe(self) -> None:
        """Check that a unit answers on the line before ``CRS97()`` (which would wait for ever)."""
        import serial

        stamp = (os.getpid() * 7919 + int(time.monotonic() * 1000)) & 0x7FFF
        with serial.Serial(
            self._tty_dev, baudrate=self._baudrate, bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE, rtscts=True, timeout=0.01,
        ) as port:
            port.write(f"\nSTAMP:{stamp}\n".encode("ascii"))
            deadline = time.monotonic() + self._io_timeout_s
            received = "\n"
            while time.monotonic() < deadline:
                self._check_abort()
                received += port.read(1024).decode("ascii", errors="replace").replace("\r", "\n")
                if f"\nSTAMP={stamp}\n" in received:
                    return
        raise Crs97Timeout(
            f"no answer from a MARS control unit on {self._tty_dev} within {self._io_timeout_s} s "
            "(is it switched on and connected?)"
        )

    def _do_initialize(self, home: bool) -> str:
        with self._cond:
            self._status = dataclasses.replace(self._status, initialized=False)
        if self._robot is None:
            self._probe()
            robot = self._robot_factory(self._tty_dev, self._baudrate)
            self._install_guards(robot._mars)
            self._install_gripper_wait(robot)
            self._robot = robot
        robot = self._robot
        budget_s = self._homing_timeout_s / self._speedup if home else 10.0 * self._io_timeout_s
        self._call(lambda: robot.initialize(home=home), budget_s, "initialize" + (" and homing" if home else ""))
        q = self._call(robot.get_q, self._io_timeout_s, "reading the joints (COORDAP?)")
        self._store_q(q)
        self._read_gripper_adc()
        with self._cond:
            self._status = dataclasses.replace(self._status, initialized=True)
        return "initialised, homed" if home else "initialised (not homed)"

    def _segment_estimate_s(self, q_from: np.ndarray, q_to: np.ndarray) -> float:
        """Real-arm duration of a move at the driver's default speeds and accelerations [s]."""
        irc_from = self._offline._joint_values_to_irc(q_from)
        irc_to = self._offline._joint_values_to_irc(q_to)
        distance = np.abs(irc_to - irc_from)
        per_joint = distance / self._speed_irc_per_s + self._speed_irc_per_s / self._accel_irc_per_s2
        return float(np.max(np.where(distance > 0, per_joint, 0.0)))

    def _do_trajectory(self, points: list[tuple[float, np.ndarray]], trajectory_id: int) -> str:
        robot = self._robot
        mars = robot._mars
        q_prev = np.asarray(self._call(robot.get_q, self._io_timeout_s, "reading the joints"), float)
        self._store_q(q_prev)
        t_prev_s = 0.0
        expected_s = 0.0
        for t_s, q in points:
            segment_s = t_s - t_prev_s
            expected_s += max(segment_s, self._segment_estimate_s(q_prev, q))
            if self._timing == "point_times":
                q_irc = robot._joint_values_to_irc(q)
                self._call(lambda: mars.coordmv(q_irc, min_time=segment_s), self._io_timeout_s, "COORDMVT")
            else:
                self._call(lambda: robot.move_to_q(q), self._io_timeout_s, "COORDMV")
            q_prev, t_prev_s = q, t_s
        budget_s = expected_s / self._speedup * self._motion_factor + self._motion_margin_s
        deadline = time.monotonic() + budget_s
        while True:
            self._check_abort()
            moving = self._call(robot.in_motion, self._io_timeout_s, "status word (ST?)")
            self._store_q(self._call(robot.get_q, self._io_timeout_s, "reading the joints"))
            if not moving:
                break
            if time.monotonic() > deadline:
                raise Crs97Timeout(f"the arm did not stop within {budget_s:.2f} s (trajectory {trajectory_id})")
            time.sleep(self._poll_period_s)
        if not self._call(mars.wait_ready, self._io_timeout_s, "ready handshake (R:)"):
            raise Crs97Error("the control unit answered FAIL! to the ready handshake")
        q_end = np.asarray(self._call(robot.get_q, self._io_timeout_s, "reading the joints"), float)
        self._store_q(q_end)
        error_rad = np.abs(q_end - points[-1][1])
        if np.any(error_rad > self._tolerance_rad):
            j = int(np.argmax(error_rad / self._tolerance_rad))
            raise Crs97Error(
                f"the arm stopped {error_rad[j]:.6f} rad from the last point at joint {j + 1} "
                f"(tolerance {self._tolerance_rad[j]:.6f} rad)"
            )
        return f"trajectory {trajectory_id} finished at its last point"

    def _do_gripper(self, adc: int, opening_m: float) -> str:
        robot = self._robot
        budget_s = self._gripper_timeout_s / self._speedup + self._io_timeout_s
        deadline = time.monotonic() + budget_s
        self._call(lambda: robot.gripper.control_position(adc), budget_s, f"gripper to {adc} (GH)")
        while True:  # sample the ADC while the gripper moves, so that its opening is seen moving
            self._check_abort()
            self._read_gripper_adc()
            if self._call(robot._mars.check_ready, self._io_timeout_s, "status word (ST?)"):
                break
            if time.monotonic() > deadline:
                raise Crs97Timeout(f"the gripper did not stop within {budget_s:.2f} s")
            time.sleep(self._poll_period_s)
        settled = self._call(robot.gripper.wait_for_motion_stop, budget_s, "gripper motion (RH:, APH?)")
        if not settled:
            raise Crs97Error("the control unit answered FAIL! while the gripper moved")
        actual_adc = self._read_gripper_adc()
        return (
            f"gripper at ADC {actual_adc:.0f} ({self.gripper_adc_to_opening_m(actual_adc):.4f} m); "
            f"commanded ADC {adc} ({opening_m:.4f} m)"
        )

    def _do_reset(self) -> str:
        robot = self._robot
        if robot is None:
            return "nothing to reset: not connected"
        self._call(robot.reset_motors, self._io_timeout_s, "PURGE")
        self._call(robot._mars.sync_cmd_fifo, self._io_timeout_s, "resynchronising (STAMP)")
        self._call(robot._mars.check_ready, self._io_timeout_s, "status word (ST?)")
        return "reset: controller errors cleared"


def _describe(exc: BaseException) -> str:
    """An exception as ``Type: message`` (a bare driver ``assert`` has no message)."""
    text = str(exc).strip()
    if isinstance(exc, AssertionError) and not text:
        text = "driver assertion failed"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
