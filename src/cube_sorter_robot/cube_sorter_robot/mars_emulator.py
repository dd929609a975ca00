"""Emulator of the MARS 8 control unit of CTU's CRS97 arm, on a pseudo-terminal. No ROS.

The real arm is driven through ``ctu_crs`` (1.0.6), which talks to the MARS 8 control unit
through ``ctu_mars_control_unit`` (0.1.3) over a serial line (19200 Bd, 8N1, RTS/CTS). No such
line exists here, so :class:`MarsEmulator` opens a pty pair, hands the slave's name
(:attr:`MarsEmulator.tty_path`, e.g. ``/dev/pts/3``) to the driver as its ``tty_dev`` and, in a
thread, answers on the master side what the unit would answer, as far as the driver's code
reveals it. It keeps six joint positions in IRC units and the gripper's position in ADC units,
moves them over (emulated) time towards the commanded targets, homes, and can be told to fail.

Usage::

    with MarsEmulator(time_scale=20.0) as emulator:
        robot = ctu_crs.CRS97(tty_dev=emulator.tty_path)
        robot.initialize()                      # hard home, then soft home

or, beside a robot node, ``python -m cube_sorter_robot.mars_emulator [--time-scale 1]``, which
prints the pty path and runs until Ctrl-C.

Framing (from ``MarsControlUnit.send_cmd``, ``read_response``, ``query``)
    Host to unit: ASCII lines ended by ``"\\n"``; a command is ``NAME[AXIS]:ARGS``, a query
    ``NAME[AXIS]?``. The driver often sends a leading ``"\\n"`` as well (empty lines are
    ignored). Unit to host: lines ended by ``"\\r\\n"`` (the driver maps ``"\\r\\n"`` and ``"\\r"``
    to ``"\\n"``). A query is answered ``NAME[AXIS]=VALUE``. The driver reads with a 10 ms serial
    time-out and loops until the answer it looks for arrives: it has no time-out of its own, so
    a unit that never answers makes it wait for ever (see :meth:`MarsEmulator.inject_fault`,
    ``"silent"`` and ``"stall"``). Axes are letters: ``A``..``F`` the six joints, ``H`` the
    gripper (``ctu_crs/params_crs97.yaml``: ``gripper.axis``); ``G`` exists but does nothing.

Commands emulated (driver function that sends each; ``x`` is an axis letter)
    =====================  ==========================================  ============================
    sent                   emulator's answer and effect                sent by
    =====================  ==========================================  ============================
    ``\\nECHO:0\\n``         echo of received characters off (on at      ``MarsControlUnit.init_
                           start, as on a terminal)                    communication``
    ``STAMP:n``            ``STAMP=n``                                 ``sync_cmd_fifo`` (in
                                                                       ``init_communication`` and
                                                                       ``CRSRobot.initialize``)
    ``\\nVER?\\n``           ``VER=<firmware string>``                   ``init_communication``
    ``\\nST?\\n``            ``ST=<status word, decimal>``; bits below   ``check_ready`` (``CRSRobot.
                                                                       in_motion``, ``initialize``,
                                                                       ``throttle_coordmv``)
    ``\\nR:\\n``             ``R!`` once every axis is ready (now or     ``wait_ready`` (``CRSRobot.
                           later), ``FAIL!`` if an axis is in error    wait_for_motion_stop``,
                           or the arm power / motion stop is off       ``hard_home``, ``soft_home``,
                                                                       ``setup_coordmv``,
                                                                       ``initialize``)
    ``\\nRx:\\n``            ``Rx!`` once axis x is ready, ``FAIL!`` if   ``Gripper.wait_for_motion_
                           it is in error                              stop`` (``RH``)
    ``PURGE:``             clears every axis error, stops all motion,  ``CRSRobot.initialize``,
                           empties the coordinated queue; no answer    ``reset_motors``
    ``STOP:``              stops all motion where it is (at once),     ``CRSRobot.initialize``
                           empties the coordinated queue; no answer
    ``RELEASE:``           stops, clears errors, releases (unpowers)   ``CRSRobot.release``
                           every axis; no answer
    ``RELEASEx:``          the same for axis x (the gripper goes       ``Gripper.release``,
                           limp where it is); no answer                ``control_position``
    ``REGMEx: REGCFGx:``   stored (readable with ``REG..x?``); no      ``CRSRobot.initialize``,
    ``REGPx: REGIx:``      answer. The driver sends some as floats     ``set_speed``,
    ``REGDx: REGMSx:``     (``REGMSA:7680.0``: ``np.rint`` returns a    ``set_acceleration``,
    ``REGACCx: REGS1x:``   float), so values parse as numbers.         ``Gripper.initialize``
    ``REGS2x:``            ``REGMS`` sets the speed [IRC*256/ms],
                           ``REGACC`` the acceleration (see Units)
    ``ANAXSETUPx:a,c``     stored; no answer                           ``Gripper.initialize``
    ``IDLEREL:t``          stored (idle release is not emulated)       ``CRSRobot.initialize``
    ``SPDTB:i,v``          stored; no answer                           ``CRSRobot.initialize``
    ``COORDGRP:A,B,..``    the axes of coordinated moves; stops them   ``setup_coordmv``
    ``COORDISCONT:d``      stored (segments are not blended: the       ``coordmv``
                           emulated arm stops at every waypoint)
    ``COORDMV:p1,..,pn``   queues a coordinated straight-line move (in ``coordmv`` (``CRSRobot.
                           IRC space) of the group to p; all axes end  ``move_to_q``,
                           together, as fast as the slowest allows     ``soft_home``)
    ``COORDMVT:t,p1,..``   the same, lasting at least t [ms]           ``coordmv(min_time=...)``
    ``\\nCOORDAP?\\n``       ``COORDAP=<time ms>,<queued>,0,p1,..,pn``:  ``get_current_q_irc``
                           three header fields (the driver skips       (``CRSRobot.get_q``)
                           them: ``resp[3:]``), then the group's
                           actual positions [IRC]
    ``HHx:``               hard home of axis x: it travels to its      ``CRSRobot.hard_home``
                           home mark at its speed, which is IRC 0      (``HHB``; ``HHA HHC``;
                           (``hh_irc`` maps q = 0 to IRC), and is      ``HHD HHE HHF``, each
                           then homed                                  block then ``R:``)
    ``Gx:p``               moves axis x alone to p. Gripper (``GH``):  ``Gripper.control_
                           position control on its ADC value; the      position``
                           fingers stop at the mechanical ends and at
                           an object (:meth:`set_gripper_object`)
    ``APx?``               ``APx=<actual position, integer>``          ``Gripper.wait_for_
                                                                       motion_stop``
    =====================  ==========================================  ============================

    Every line the emulator does not recognise, or whose arguments it cannot parse, is recorded
    in :attr:`MarsEmulator.rejected_commands` and not answered (the driver's own code shows no
    answer to a bad command; a test can assert that the list stays empty).

Status word (``ST``), the bits ``MarsControlUnit.check_ready`` reads
    ``0x8`` an axis is in error (check_ready raises ``Exception("Check ready: error.")``),
    ``0x10`` busy: an axis moves, homes, or the coordinated queue is not empty,
    ``0x80`` the coordinated queue is (nearly) full (``throttle_coordmv`` waits while set),
    ``0x10000`` arm power is off, ``0x20000`` motion stop (both make check_ready raise).

Errors (what makes the driver raise or report ``FAIL!``)
    A coordinated or single-axis target outside the axis's range (by default the encoder
    bounds of ``params_crs97.yaml``, the same ``ctu_crs`` turns into ``q_min``/``q_max``), a
    ``COORDMV`` whose count of positions is not the group's, or a queue overflow, puts the axis
    in error: all motion halts, the queue empties, ``ST`` has bit ``0x8``, ``R:`` answers
    ``FAIL!`` until ``PURGE:`` or ``RELEASE:``. Motion commands while the arm power is off or
    the motion stop is pressed are dropped and ``R:`` answers ``FAIL!``.
    ASSUMPTION: that the unit checks the range itself is the emulator's choice; the driver
    only checks ``in_limits`` (with an ``assert``) before ``move_to_q``.

Units (``ctu_crs/crs_robot.py``)
    Joint positions are IRC (encoder counts, quadrature): IRC per degree = counts per motor
    revolution * gearing * 4 / 360 * direction: A, B ``1000*100*4/360 = 1111.1``; C ``-1111.1``;
    D ``-500*101*4/360 = -561.1``; E ``-555.6``; F ``-561.1``. ``q_rad -> irc =
    rint(deg(q) * irc_per_deg + hh_irc)``, so one IRC is 1.6e-5 rad (A-C) or 3.1e-5 rad (D-F).
    Speed ``REGMS`` is IRC*256 per ms: ``irc_per_s = REGMS * 1000 / 256`` (A's default 7680 is
    30000 IRC/s = 27 deg/s). Acceleration ``REGACC`` is read as (IRC*256/ms) per ms:
    ``irc_per_s2 = REGACC * 1e6 / 256``. ASSUMPTION: ``ctu_crs`` calls the unit "IRC/msec";
    this reading gives the default values a ramp of about 0.4 s on every big joint, the other
    (IRC/ms^2) a ramp of 1.6 ms. The gripper's position is the 10-bit ADC value of its
    position sensor (``ANAXSETUPH:10,...``); ``ctu_crs`` uses 1001 (open) to 48 (closed).

Time
    All motion runs on an emulated clock that advances ``time_scale`` times faster than the
    wall clock, so a test can home and move in a fraction of a second. Replies are written at
    once (no 19200 Bd pacing); output the host does not read is dropped when the pty's buffer
    is full, as a UART would overrun. With ``external_clock=True`` the clock stands still
    until its owner calls :meth:`MarsEmulator.advance` (the digital twin, ``twin.py``, steps
    it with its physics, so emulated time is simulated time).

A plant outside the emulator (the twin)
    :meth:`MarsEmulator.advance` returns a :class:`MarsSnapshot` with the joint positions and
    the gripper's set-point (what its position controller drives the fingers to), and
    :meth:`MarsEmulator.set_gripper_feedback` gives the emulator the gripper position the
    plant measured: ``APH?`` then answers it, as the real unit answers its position sensor,
    while the set-point goes on as commanded (fingers stopped by a cube read the cube's width).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import errno
import logging
import math
import os
import re
import select
import signal
import sys
import threading
import time
import tty
from importlib import resources
from typing import Final, Sequence

import numpy as np
import yaml

_LOG = logging.getLogger(__name__)

#: The six joint axes, in the order of ``ctu_crs`` joint vectors.
ARM_AXES: Final[str] = "ABCDEF"
#: Every axis letter the unit knows.
ALL_AXES: Final[str] = "ABCDEFGH"
#: The gripper's axis (``params_crs97.yaml``: ``gripper.axis``).
GRIPPER_AXIS: Final[str] = "H"

#: Status word bits (``MarsControlUnit.check_ready``).
ST_ERROR: Final[int] = 0x8
ST_BUSY: Final[int] = 0x10
ST_COORD_QUEUE_FULL: Final[int] = 0x80
ST_ARM_POWER_OFF: Final[int] = 0x10000
ST_MOTION_STOP: Final[int] = 0x20000

#: IRC counts per degree of each joint, signed by direction (``CRSRobot.__init__``).
IRC_PER_DEG: Final[np.ndarray] = (
    np.array([1000, 1000, 1000, 500, 500, 500], dtype=float)
    * np.array([100, 100, 100, 101, 100, 101], dtype=float)
    * 4.0
    / 360.0
    * np.array([1, 1, -1, -1, -1, -1], dtype=float)
)

#: The soft-home pose of ``CRSRobot.q_home`` [deg]; the emulated arm starts parked there.
Q_HOME_DEG: Final[tuple[float, ...]] = (0.0, 0.0, -45.0, 0.0, -45.0, 0.0)

#: ``throttle_coordmv`` checks the queue only once per 21 ``coordmv`` calls, so the "queue
#: full" bit is raised while fewer than this many slots are free (assumption of the emulator).
_THROTTLE_HEADROOM: Final[int] = 21

FAULT_KINDS: Final[tuple[str, ...]] = ("FAIL!", "stall", "motion_stop", "power_off", "silent")

_AXIS_COMMAND = re.compile(
    r"^(REGME|REGMS|REGACC|REGCFG|REGP|REGI|REGD|REGS1|REGS2|ANAXSETUP|RELEASE|HH|AP|R|G)([A-H])$"
)


def crs97_parameters() -> dict:
    """The CRS97 parameters ``ctu_crs`` ships (``params_crs97.yaml``), as a dict."""
    text = resources.files("ctu_crs").joinpath("params_crs97.yaml").read_text(encoding="utf-8")
    return yaml.safe_load(text)


def _default_arm_limits_irc() -> list[tuple[float, float]]:
    params = crs97_parameters()
    lower, upper = params["lower_bound_irc"], params["upper_bound_irc"]
    return [(float(min(a, b)), float(max(a, b))) for a, b in zip(lower, upper)]


def _default_initial_q_irc() -> np.ndarray:
    hh_irc = np.asarray(crs97_parameters()["hh_irc"], dtype=float)
    return np.rint(np.asarray(Q_HOME_DEG) * IRC_PER_DEG + hh_irc)


def speed_irc_per_s(regms_irc256_per_ms: float) -> float:
    """A ``REGMS`` value [IRC*256/ms] as a speed [IRC/s]."""
    return float(regms_irc256_per_ms) * 1000.0 / 256.0


def acceleration_irc_per_s2(regacc: float) -> float:
    """A ``REGACC`` value [(IRC*256/ms)/ms] as an acceleration [IRC/s^2] (see Units)."""
    return float(regacc) * 1.0e6 / 256.0


@dataclasses.dataclass
class _Profile:
    """A straight-line move from ``start`` to ``goal`` with a trapezoidal speed profile.

    ``duration_s`` and ``ramp_s`` (time to full speed) are emulated seconds; ``elapsed_s``
    advances with the emulated clock.
    """

    start: np.ndarray
    goal: np.ndarray
    duration_s: float
    ramp_s: float
    elapsed_s: float = 0.0

    @property
    def done(self) -> bool:
        return self.elapsed_s >= self.duration_s

    def fraction(self) -> float:
        """Path parameter in [0, 1] at ``elapsed_s``."""
        total, ramp = self.duration_s, self.ramp_s
        if total <= 0.0:
            return 1.0
        t = min(max(self.elapsed_s, 0.0), total)
        peak = 1.0 / (total - ramp)  # normalised cruise speed
        if ramp <= 0.0:
            return t / total
        accel = peak / ramp
        if t < ramp:
            return 0.5 * accel * t * t
        if t <= total - ramp:
            return 0.5 * accel * ramp * ramp + peak * (t - ramp)
        rest = total - t
        return 1.0 - 0.5 * accel * rest * rest

    def position(self) -> np.ndarray:
        if self.done:
            return self.goal.copy()
        return self.start + (self.goal - self.start) * self.fraction()


def _make_profile(
    start: np.ndarray,
    goal: np.ndarray,
    speed_per_s: np.ndarray,
    accel_per_s2: np.ndarray,
    min_duration_s: float = 0.0,
) -> _Profile:
    """The coordinated move: its duration is that of the slowest axis (trapezoid with its own
    speed and acceleration), at least ``min_duration_s``; every axis follows the same
    normalised profile, so all arrive together."""
    distance = np.abs(goal - start)
    durations = np.zeros(len(distance))
    ramps = np.zeros(len(distance))
    for i, (d, v, a) in enumerate(zip(distance, speed_per_s, accel_per_s2)):
        if d <= 0.0:
            continue
        v = max(float(v), 1e-9)
        if not math.isfinite(a) or a <= 0.0:
            durations[i] = d / v
        elif d >= v * v / a:
            ramps[i] = v / a
            durations[i] = d / v + ramps[i]
        else:
            ramps[i] = math.sqrt(d / a)
            durations[i] = 2.0 * ramps[i]
    k = int(np.argmax(durations)) if len(durations) else 0
    slowest_s = float(durations[k]) if len(durations) else 0.0
    duration_s = max(slowest_s, float(min_duration_s))
    ramp_s = float(ramps[k]) * duration_s / slowest_s if slowest_s > 0.0 else 0.0
    ramp_s = min(ramp_s, 0.5 * duration_s)
    return _Profile(start.astype(float), goal.astype(float), duration_s, ramp_s)


@dataclasses.dataclass
class _Axis:
    name: str
    position: float  # actual position [IRC, or ADC for the gripper]
    lower: float  # range [same unit]: a target outside is an error (arm) or a stop (gripper)
    upper: float
    speed_per_s: float
    accel_per_s2: float
    registers: dict = dataclasses.field(default_factory=dict)
    homed: bool = False
    error: str = ""  # non-empty: the axis is in error; the text says why
    released: bool = True
    profile: _Profile | None = None  # a single-axis move (G or HH)
    homing: bool = False


@dataclasses.dataclass(frozen=True)
class MarsSnapshot:
    """What the emulated unit holds at one instant."""

    #: Actual positions of the joint axes A..F [IRC], shape (6,).
    q_irc: np.ndarray
    #: Actual gripper position [ADC units].
    gripper_adc: float
    #: Whether each joint axis A..F has been hard-homed.
    homed: tuple[bool, ...]
    #: The status word ``ST?`` answers.
    status_word: int
    #: Axis letter -> error text, for the axes in error.
    errors: dict
    #: Emulated time since the start [s].
    emulated_time_s: float
    #: The gripper's set-point [ADC units]: where its controller drives the fingers (equals
    #: ``gripper_adc`` unless a plant reports another position, ``set_gripper_feedback``).
    gripper_setpoint_adc: float = math.nan


class MarsEmulator:
    """A MARS 8 control unit with a CRS97 arm and gripper, behind a pty.

    Args:
        time_scale: emulated seconds per wall second (> 0); 1 is real time.
        initial_q_irc: joint positions A..F at power-up [IRC], shape (6,); default the
            soft-home pose (where the arm is parked).
        arm_limits_irc: six (min, max) ranges [IRC] outside which a target is an error;
            default the encoder bounds of ``params_crs97.yaml``.
        gripper_range_adc: (min, max) mechanical ends of the gripper [ADC units].
        initial_gripper_adc: gripper position at power-up [ADC units].
        require_homing: when True a move of an axis not yet homed is an error (an emulator
            policy, off by default: the driver shows nothing of it).
        coord_queue_capacity: coordinated moves the unit can queue (> 21); one more is an
            overflow error.
        firmware: the text ``VER?`` answers.
        tick_s: wall period of the emulator's loop [s].
        external_clock: when True emulated time advances only in :meth:`advance` (its
            owner's clock, e.g. a physics simulation); ``time_scale`` is then unused.
    """

    def __init__(
        self,
        *,
        time_scale: float = 1.0,
        initial_q_irc: Sequence[float] | None = None,
        arm_limits_irc: Sequence[tuple[float, float]] | None = None,
        gripper_range_adc: tuple[float, float] = (20.0, 1020.0),
        initial_gripper_adc: float = 600.0,
        require_homing: bool = False,
        coord_queue_capacity: int = 64,
        firmware: str = "MARS8 emulator (cube_sorter)",
        tick_s: float = 0.002,
        external_clock: bool = False,
    ) -> None:
        if not (math.isfinite(time_scale) and time_scale > 0.0):
            raise ValueError(f"time_scale must be a positive number, got {time_scale!r}")
        if coord_queue_capacity <= _THROTTLE_HEADROOM:
            raise ValueError(
                f"coord_queue_capacity must exceed {_THROTTLE_HEADROOM}, got {coord_queue_capacity}"
            )
        if not (tick_s > 0.0):
            raise ValueError(f"tick_s must be positive, got {tick_s!r}")
        q0 = _default_initial_q_irc() if initial_q_irc is None else np.asarray(initial_q_irc, float)
        if q0.shape != (len(ARM_AXES),) or not np.all(np.isfinite(q0)):
            raise ValueError(f"initial_q_irc must be 6 finite numbers, got {initial_q_irc!r}")
        limits = _default_arm_limits_irc() if arm_limits_irc is None else list(arm_limits_irc)
        if len(limits) != len(ARM_AXES) or any(len(r) != 2 or r[0] > r[1] for r in limits):
            raise ValueError(f"arm_limits_irc must be six (min, max) pairs, got {arm_limits_irc!r}")
        g_min, g_max = (float(v) for v in gripper_range_adc)
        if not g_min < g_max:
            raise ValueError(f"gripper_range_adc must be (min, max), got {gripper_range_adc!r}")
        if not g_min <= initial_gripper_adc <= g_max:
            raise ValueError(
                f"initial_gripper_adc {initial_gripper_adc} is outside gripper_range_adc {gripper_range_adc}"
            )

        params = crs97_parameters()
        speeds = params["default_speed_irc256_per_ms"]
        accels = params["default_acceleration_irc_per_ms"]
        self._axes: dict[str, _Axis] = {}
        for i, name in enumerate(ARM_AXES):
            self._axes[name] = _Axis(
                name=name,
                position=float(q0[i]),
                lower=float(limits[i][0]),
                upper=float(limits[i][1]),
                speed_per_s=speed_irc_per_s(speeds[i]),
                accel_per_s2=acceleration_irc_per_s2(accels[i]),
            )
        # Axis G: present on a MARS 8, nothing attached.
        self._axes["G"] = _Axis("G", 0.0, -1e9, 1e9, speed_irc_per_s(7680), math.inf, homed=True)
        # The gripper: analog axis, no acceleration limit, mechanical ends as its range.
        self._axes[GRIPPER_AXIS] = _Axis(
            GRIPPER_AXIS, float(initial_gripper_adc), g_min, g_max, speed_irc_per_s(500), math.inf,
            homed=True,
        )

        self._time_scale = float(time_scale)
        self._require_homing = bool(require_homing)
        self._queue_capacity = int(coord_queue_capacity)
        self._firmware = firmware
        self._tick_s = float(tick_s)
        self._external_clock = bool(external_clock)
        self._gripper_feedback_adc: float | None = None

        self._group: str = ""
        self._coord_queue: collections.deque = collections.deque()  # (goal ndarray, min_time_s)
        self._coord_profile: _Profile | None = None
        self._globals: dict[str, str] = {}  # IDLEREL, SPDTB, COORDISCONT
        self._echo = True
        self._line = ""
        self._waiters: list[str | None] = []  # None: "R:", a letter: "Rx:"
        self._pending_faults: list[tuple[float, str, str]] = []  # (wall due, kind, axis)
        self._stalled = False
        self._silent = False
        self._arm_power_off = False
        self._motion_stop = False
        self._gripper_object_adc: float | None = None
        self._emulated_time_s = 0.0
        self._dropped_output_bytes = 0

        #: Every line received, in order (bounded).
        self.command_log: collections.deque = collections.deque(maxlen=10000)
        #: Lines not recognised or not parsed: ``(line, reason)``.
        self.rejected_commands: list[tuple[str, str]] = []

        self._lock = threading.RLock()
        self._master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)  # a raw line, like a UART; pyserial sets the same on open
        os.set_blocking(self._master_fd, False)
        self._tty_path = os.ttyname(self._slave_fd)
        self._closed = False
        self._stop_event = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mars-emulator", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public interface
    @property
    def tty_path(self) -> str:
        """The pty slave device [path] to give ``ctu_crs.CRS97(tty_dev=...)``."""
        return self._tty_path

    @property
    def time_scale(self) -> float:
        """Emulated seconds per wall second."""
        return self._time_scale

    def snapshot(self) -> MarsSnapshot:
        """A consistent copy of the unit's state."""
        with self._lock:
            return self._snapshot()

    def _snapshot(self) -> MarsSnapshot:
        return MarsSnapshot(
            q_irc=np.array([self._axes[a].position for a in ARM_AXES]),
            gripper_adc=self._gripper_position_adc(),
            homed=tuple(self._axes[a].homed for a in ARM_AXES),
            status_word=self._status_word(),
            errors={a.name: a.error for a in self._axes.values() if a.error},
            emulated_time_s=self._emulated_time_s,
            gripper_setpoint_adc=self._axes[GRIPPER_AXIS].position,
        )

    def advance(self, dt_s: float) -> MarsSnapshot:
        """With ``external_clock``: move everything on by ``dt_s`` emulated seconds, answer the
        ``R:`` waits that became due, and return the state after it. Raises ``RuntimeError``
        without ``external_clock`` (the emulator's own thread keeps the time then)."""
        if not self._external_clock:
            raise RuntimeError("advance() needs MarsEmulator(external_clock=True)")
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s must be >= 0, got {dt_s!r}")
        with self._lock:
            self._advance(dt_s)
            self._apply_due_faults(time.monotonic())
            self._service_waiters()
            return self._snapshot()

    def set_gripper_feedback(self, position_adc: float | None) -> None:
        """The gripper position a plant measured [ADC units]: ``APH?`` and snapshots report
        it from now on; None: the emulator's own position again."""
        if position_adc is not None and not math.isfinite(position_adc):
            raise ValueError(f"position_adc must be finite or None, got {position_adc!r}")
        with self._lock:
            self._gripper_feedback_adc = None if position_adc is None else float(position_adc)

    def _gripper_position_adc(self) -> float:
        if self._gripper_feedback_adc is not None:
            return self._gripper_feedback_adc
        return self._axes[GRIPPER_AXIS].position

    def q_irc(self) -> np.ndarray:
        """Actual joint positions A..F [IRC], shape (6,)."""
        return self.snapshot().q_irc

    def register(self, name: str, axis: str) -> float | None:
        """The value last set with ``<name><axis>:`` (e.g. ``register("REGMS", "A")``)."""
        with self._lock:
            return self._axes[axis].registers.get(name)

    def inject_fault(self, kind: str, *, axis: str = "A", delay_s: float = 0.0) -> None:
        """Make the unit fail, now or after ``delay_s`` wall seconds.

        Kinds:
            ``"FAIL!"``: axis ``axis`` goes into error (as on a following error or a limit
            switch): all motion halts, ``ST`` has bit 0x8, ``R:`` answers ``FAIL!``. ``PURGE:``
            or ``RELEASE:`` clears it.
            ``"stall"``: motion freezes where it is but the unit stays busy and never answers
            ``R:`` (a jammed joint); ``STOP:`` ends the motion, :meth:`clear_faults` the stall.
            ``"motion_stop"`` / ``"power_off"``: the motion-stop button / arm power: motion
            halts, ``ST`` has bit 0x20000 / 0x10000, ``R:`` answers ``FAIL!``, until
            :meth:`clear_faults` (the operator's buttons).
            ``"silent"``: the unit answers nothing and ignores input until :meth:`clear_faults`.
        """
        if kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {FAULT_KINDS}, got {kind!r}")
        if axis not in ALL_AXES:
            raise ValueError(f"axis must be one of {ALL_AXES!r}, got {axis!r}")
        if not (math.isfinite(delay_s) and delay_s >= 0.0):
            raise ValueError(f"delay_s must be >= 0, got {delay_s!r}")
        with self._lock:
            if delay_s == 0.0:
                self._apply_fault(kind, axis)
            else:
                self._pending_faults.append((time.monotonic() + delay_s, kind, axis))

    def clear_faults(self) -> None:
        """The operator's part: release the motion stop, restore arm power, free a stalled
        joint, wake a silent unit. Axis errors stay until the host sends ``PURGE:``."""
        with self._lock:
            self._pending_faults.clear()
            self._stalled = False
            self._silent = False
            self._arm_power_off = False
            self._motion_stop = False

    def set_gripper_object(self, position_adc: float | None) -> None:
        """Put an object between the fingers: closing stops at ``position_adc`` [ADC units]
        (the opening at which the fingers touch it); None removes it."""
        if position_adc is not None and not math.isfinite(position_adc):
            raise ValueError(f"position_adc must be finite or None, got {position_adc!r}")
        with self._lock:
            self._gripper_object_adc = None if position_adc is None else float(position_adc)
            gripper = self._axes[GRIPPER_AXIS]
            self._apply_gripper_object(gripper.position)

    def close(self) -> None:
        """Stop the thread and close both pty ends. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._stop_event.set()
        self._thread.join(timeout=2.0)
        for fd in (self._master_fd, self._slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "MarsEmulator":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        last_wall_s = time.monotonic()
        while not self._stop_event.is_set():
            try:
                readable, _, _ = select.select([self._master_fd], [], [], self._tick_s)
            except (OSError, ValueError):
                return
            data = b""
            if readable:
                try:
                    data = os.read(self._master_fd, 4096)
                except BlockingIOError:
                    pass
                except OSError as exc:
                    if exc.errno != errno.EIO:  # EIO: no slave open for a moment
                        return
                    time.sleep(self._tick_s)
            with self._lock:
                now_s = time.monotonic()
                if not self._external_clock:
                    self._advance((now_s - last_wall_s) * self._time_scale)
                last_wall_s = now_s
                self._apply_due_faults(now_s)
                if data and not self._silent:
                    self._feed(data.decode("ascii", errors="replace"))
                self._service_waiters()

    def _send(self, text: str) -> None:
        if self._silent:
            return
        payload = text.encode("ascii", errors="replace")
        try:
            written = os.write(self._master_fd, payload)
        except BlockingIOError:
            written = 0
        except OSError:
            return
        if written < len(payload):
            self._dropped_output_bytes += len(payload) - written

    def _reply(self, line: str) -> None:
        self._send(line + "\r\n")

    def _feed(self, text: str) -> None:
        for ch in text:
            if self._echo:
                self._send("\r\n" if ch in "\r\n" else ch)
            if ch in "\r\n":
                line, self._line = self._line, ""
                self._handle_line(line)
            else:
                self._line += ch

    # ------------------------------------------------------------------ commands
    def _reject(self, line: str, reason: str) -> None:
        self.rejected_commands.append((line, reason))
        _LOG.warning("MARS emulator: rejected %r: %s", line, reason)

    def _handle_line(self, raw: str) -> None:
        line = raw.strip()
        if not line:
            return
        self.command_log.append(line)
        _LOG.debug("MARS emulator <- %s", line)
        if line.endswith("?"):
            self._query(line[:-1].strip().upper(), line)
            return
        head, sep, args = line.partition(":")
        if not sep:
            self._reject(line, "neither a command (':') nor a query ('?')")
            return
        try:
            self._command(head.strip().upper(), args.strip(), line)
        except ValueError as exc:
            self._reject(line, f"bad arguments: {exc}")

    def _query(self, head: str, line: str) -> None:
        if head == "ST":
            self._reply(f"ST={self._status_word()}")
        elif head == "VER":
            self._reply(f"VER={self._firmware}")
        elif head == "COORDAP":
            fields = [str(int(self._emulated_time_s * 1000.0) & 0x7FFFFFFF), str(len(self._coord_queue)), "0"]
            fields += [str(int(round(self._axes[a].position))) for a in self._group]
            self._reply("COORDAP=" + ",".join(fields))
        elif head in ("IDLEREL", "SPDTB", "COORDISCONT") and head in self._globals:
            self._reply(f"{head}={self._globals[head]}")
        else:
            match = _AXIS_COMMAND.match(head)
            if match and match.group(1) == "AP":
                letter = match.group(2)
                position = self._gripper_position_adc() if letter == GRIPPER_AXIS else self._axes[letter].position
                self._reply(f"{head}={int(round(position))}")
            elif match and match.group(1).startswith("REG"):
                value = self._axes[match.group(2)].registers.get(match.group(1))
                if value is None:
                    self._reject(line, "register never set")
                else:
                    self._reply(f"{head}={int(round(value))}")
            else:
                self._reject(line, "unknown query")

    def _command(self, head: str, args: str, line: str) -> None:
        if head == "ECHO":
            self._echo = _number(args) != 0
        elif head == "STAMP":
            self._reply(f"STAMP={int(_number(args))}")
        elif head == "PURGE":
            for axis in self._axes.values():
                axis.error = ""
            self._halt_all()
        elif head == "STOP":
            self._halt_all()
        elif head == "RELEASE":
            self._halt_all()
            for axis in self._axes.values():
                axis.error = ""
                axis.released = True
        elif head in ("IDLEREL", "SPDTB", "COORDISCONT"):
            for value in args.split(","):
                _number(value)  # raises ValueError on a malformed argument
            self._globals[head] = args
        elif head == "COORDGRP":
            axes = [a.strip().upper() for a in args.split(",") if a.strip()]
            if not axes or any(a not in ALL_AXES or len(a) != 1 for a in axes) or len(set(axes)) != len(axes):
                raise ValueError(f"COORDGRP needs distinct axis letters, got {args!r}")
            self._coord_profile = None
            self._coord_queue.clear()
            self._group = "".join(axes)
        elif head in ("COORDMV", "COORDMVT"):
            values = [_number(v) for v in args.split(",")] if args else []
            min_time_s = 0.0
            if head == "COORDMVT":
                if not values:
                    raise ValueError("COORDMVT needs a time")
                min_time_s, values = max(values[0], 0.0) / 1000.0, values[1:]
            self._queue_coordinated(np.rint(np.asarray(values, dtype=float)), min_time_s, line)
        elif head == "R":
            self._waiters.append(None)
        else:
            match = _AXIS_COMMAND.match(head)
            if not match:
                self._reject(line, "unknown command")
                return
            name, letter = match.groups()
            axis = self._axes[letter]
            if name.startswith("REG"):
                axis.registers[name] = _number(args)
                if name == "REGMS":
                    axis.speed_per_s = speed_irc_per_s(max(axis.registers[name], 1.0))
                elif name == "REGACC" and letter != GRIPPER_AXIS:
                    axis.accel_per_s2 = acceleration_irc_per_s2(max(axis.registers[name], 1.0))
            elif name == "ANAXSETUP":
                axis.registers[name] = [_number(v) for v in args.split(",")]
            elif name == "RELEASE":
                self._halt_axis(letter)
                axis.error = ""
                axis.released = True
            elif name == "R":
                self._waiters.append(letter)
            elif name == "HH":
                self._start_single(letter, 0.0, line, homing=True)
            elif name == "G":
                self._start_single(letter, float(np.rint(_number(args))), line, homing=False)
            else:  # "AP" as a command
                self._reject(line, "AP is a query (APx?)")

    # ------------------------------------------------------------------ motion
    def _motion_refused(self, line: str, letters: str) -> bool:
        """True (and logged) when a motion command cannot be obeyed now."""
        if self._arm_power_off or self._motion_stop:
            _LOG.warning("MARS emulator: %r dropped: arm power off / motion stop", line)
            return True
        errors = [self._axes[a].error for a in letters if self._axes[a].error]
        if errors:
            _LOG.warning("MARS emulator: %r dropped: axis in error (%s)", line, errors[0])
            return True
        return False

    def _queue_coordinated(self, goal: np.ndarray, min_time_s: float, line: str) -> None:
        if not self._group:
            self._fault(ARM_AXES[0], f"{line!r}: no COORDGRP set")
            return
        if len(goal) != len(self._group):
            self._fault(self._group[0], f"{line!r}: {len(goal)} positions for group {self._group}")
            return
        if self._motion_refused(line, self._group):
            return
        for letter, value in zip(self._group, goal):
            if self._out_of_range(letter, value, line):
                return
        if len(self._coord_queue) >= self._queue_capacity:
            self._fault(self._group[0], f"{line!r}: coordinated queue overflow")
            return
        self._coord_queue.append((goal, min_time_s))
        for letter in self._group:
            self._axes[letter].released = False

    def _out_of_range(self, letter: str, value: float, line: str) -> bool:
        axis = self._axes[letter]
        if self._require_homing and not axis.homed:
            self._fault(letter, f"{line!r}: axis {letter} is not homed")
            return True
        if letter == GRIPPER_AXIS:
            return False  # the fingers stop at the mechanical ends
        if not axis.lower <= value <= axis.upper:
            self._fault(letter, f"{line!r}: target {value:.0f} of axis {letter} outside [{axis.lower:.0f}, {axis.upper:.0f}]")
            return True
        return False

    def _start_single(self, letter: str, target: float, line: str, *, homing: bool) -> None:
        axis = self._axes[letter]
        if self._motion_refused(line, letter):
            return
        if not homing and self._out_of_range(letter, target, line):
            return
        if self._group and letter in self._group:
            self._coord_profile = None
            self._coord_queue.clear()
        axis.profile = _make_profile(
            np.array([axis.position]), np.array([target]),
            np.array([axis.speed_per_s]), np.array([axis.accel_per_s2]),
        )
        axis.homing = homing
        axis.released = False

    def _halt_axis(self, letter: str) -> None:
        axis = self._axes[letter]
        axis.profile = None
        axis.homing = False
        if self._group and letter in self._group:
            self._coord_profile = None
            self._coord_queue.clear()

    def _halt_all(self) -> None:
        self._coord_profile = None
        self._coord_queue.clear()
        for axis in self._axes.values():
            axis.profile = None
            axis.homing = False

    def _fault(self, letter: str, message: str) -> None:
        _LOG.warning("MARS emulator: axis %s in error: %s", letter, message)
        self._axes[letter].error = message
        self._halt_all()

    def _apply_fault(self, kind: str, letter: str) -> None:
        _LOG.info("MARS emulator: injected fault %s (axis %s)", kind, letter)
        if kind == "FAIL!":
            self._fault(letter, "injected fault")
        elif kind == "stall":
            self._stalled = True
        elif kind == "motion_stop":
            self._motion_stop = True
            self._halt_all()
        elif kind == "power_off":
            self._arm_power_off = True
            self._halt_all()
        elif kind == "silent":
            self._silent = True

    def _apply_due_faults(self, now_s: float) -> None:
        due = [f for f in self._pending_faults if f[0] <= now_s]
        if due:
            self._pending_faults = [f for f in self._pending_faults if f[0] > now_s]
            for _, kind, letter in due:
                self._apply_fault(kind, letter)

    def _apply_gripper_object(self, previous_adc: float) -> None:
        """Clamp the gripper's new position (its set-point while it moves) to the mechanical
        ends and, if the fingers were at or beyond an object, to the object."""
        gripper = self._axes[GRIPPER_AXIS]
        lowest = gripper.lower
        obj = self._gripper_object_adc
        if obj is not None and previous_adc >= obj - 0.5:
            lowest = max(lowest, obj)
        gripper.position = min(max(gripper.position, lowest), gripper.upper)

    def _advance(self, dt_s: float) -> None:
        """Move everything on by ``dt_s`` emulated seconds."""
        self._emulated_time_s += dt_s
        if self._stalled:
            return
        budget_s = dt_s
        while budget_s > 0.0 or (self._coord_profile is None and self._coord_queue):
            if self._coord_profile is None:
                if not self._coord_queue:
                    break
                goal, min_time_s = self._coord_queue.popleft()
                start = np.array([self._axes[a].position for a in self._group])
                self._coord_profile = _make_profile(
                    start, goal,
                    np.array([self._axes[a].speed_per_s for a in self._group]),
                    np.array([self._axes[a].accel_per_s2 for a in self._group]),
                    min_time_s,
                )
            profile = self._coord_profile
            step_s = min(budget_s, max(profile.duration_s - profile.elapsed_s, 0.0))
            profile.elapsed_s += step_s
            budget_s -= step_s
            for letter, value in zip(self._group, profile.position()):
                self._axes[letter].position = float(value)
            if profile.done:
                self._coord_profile = None
            else:
                break
        for axis in self._axes.values():
            if axis.profile is None:
                continue
            previous = axis.position
            axis.profile.elapsed_s += dt_s
            axis.position = float(axis.profile.position()[0])
            if axis.profile.done:
                axis.profile = None
                if axis.homing:
                    axis.homing = False
                    axis.homed = True
                    axis.position = 0.0
            if axis.name == GRIPPER_AXIS:
                self._apply_gripper_object(previous)

    # ------------------------------------------------------------------ status
    def _busy(self, letter: str | None) -> bool:
        if letter is None:
            return (
                self._coord_profile is not None
                or bool(self._coord_queue)
                or any(a.profile is not None for a in self._axes.values())
            )
        coordinated = letter in self._group and (self._coord_profile is not None or bool(self._coord_queue))
        return coordinated or self._axes[letter].profile is not None

    def _status_word(self) -> int:
        word = 0
        if any(a.error for a in self._axes.values()):
            word |= ST_ERROR
        if self._busy(None):
            word |= ST_BUSY
        if len(self._coord_queue) > self._queue_capacity - _THROTTLE_HEADROOM:
            word |= ST_COORD_QUEUE_FULL
        if self._arm_power_off:
            word |= ST_ARM_POWER_OFF
        if self._motion_stop:
            word |= ST_MOTION_STOP
        return word

    def _service_waiters(self) -> None:
        if not self._waiters or self._silent:
            return
        remaining: list[str | None] = []
        for letter in self._waiters:
            letters = ALL_AXES if letter is None else letter
            failed = self._arm_power_off or self._motion_stop or any(self._axes[a].error for a in letters)
            if failed:
                self._reply("FAIL!")
            elif self._busy(letter):
                remaining.append(letter)
            else:
                self._reply("R!" if letter is None else f"R{letter}!")
        self._waiters = remaining


def _number(text: str) -> float:
    """A numeric argument; accepts "7680" and "7680.0" (what ``np.rint`` makes the driver send)."""
    value = float(text.strip())
    if not math.isfinite(value):
        raise ValueError(f"not a finite number: {text!r}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cube_sorter_robot.mars_emulator``: print the pty path, run until Ctrl-C."""
    parser = argparse.ArgumentParser(
        prog="python -m cube_sorter_robot.mars_emulator",
        description="Emulate the MARS 8 control unit of the CRS97 arm on a pseudo-terminal.",
    )
    parser.add_argument("--time-scale", type=float, default=1.0,
                        help="emulated seconds per wall second (default 1: real time)")
    parser.add_argument("--require-homing", action="store_true",
                        help="refuse moves of axes not yet hard-homed")
    parser.add_argument("--verbose", action="store_true", help="log every command received")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(message)s")
    try:
        emulator = MarsEmulator(time_scale=args.time_scale, require_homing=args.require_homing)
    except ValueError as exc:
        parser.error(str(exc))
    done = threading.Event()
    # Ctrl-C and SIGTERM end the loop below; handlers first, so that a signal arriving right
    # after the path is printed still ends the program cleanly (exit 0, no traceback).
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print(emulator.tty_path, flush=True)
    print(
        f"MARS emulator on {emulator.tty_path} (time scale {emulator.time_scale:g}); e.g.\n"
        f"  ros2 run cube_sorter_robot robot_node --ros-args -p backend:=crs97 "
        f"-p tty_dev:={emulator.tty_path}\nCtrl-C to stop.",
        file=sys.stderr, flush=True,
    )
    try:
        while not done.wait(0.2):
            pass
    finally:
        emulator.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
