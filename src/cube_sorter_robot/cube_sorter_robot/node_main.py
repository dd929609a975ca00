"""The main() every cube_sorter node shares: init, spin, a clean exit on Ctrl-C or SIGTERM.

A node stopped by SIGINT or SIGTERM exits 0 without a traceback, promptly, after its cleanup: the
executor is shut down, the node's ``destroy_node`` runs (robot_node closes its backend there), then
the context's ``on_shutdown`` callbacks. A configuration error raised by the node's constructor
(one of ``config_errors``) is printed as one line on stderr, exit 1.

Why a waker thread: rclpy's signal handler (its own C++ thread) first triggers the executors'
signal guard conditions and only then calls ``rcl_shutdown``, without the Python ``on_shutdown``
callbacks that would wake them once more. An executor that wakes in between sees a valid context
and waits again; with no timer in its node (planner_node, marker_detector_node, camera_node
without a rate) nothing ever woke it, and the process sat in ``rcl_wait`` until it was killed.
``_ShutdownWaker`` looks at the context every ``WAKE_PERIOD_S`` and wakes the executor once the
context is shut down, so the wait ends whatever the executor and whenever the signal came.

Why an exit watchdog: about one stop in 50 to 80 of robot_node (two executor threads, a physics
thread) logged its cleanup and then did not exit, until killed 10 s later; no such hang was caught
under gdb. Once the main thread has finished (the interpreter is exiting, the cleanup has run),
``_ExitWatchdog`` gives the exit ``EXIT_GRACE_S``; a process still alive then prints the stacks of
its threads on stderr (what held it) and ends with the exit code the node chose. A kernel alarm
(``EXIT_ALARM_S``) ends a process that hangs where no Python thread runs any more.

``CheckedParameters`` (a mixin before ``Node``): every node refuses a bad ``ros2 param set`` the same
way, with one line naming the parameter and what it takes (its type and range, or the node's own
check of it).
"""
from __future__ import annotations

import faulthandler
import math
import os
import signal
import sys
import threading
from typing import Callable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor

#: What rclpy raises for a parameter value out of its declared range or of the wrong type.
PARAMETER_ERRORS = (InvalidParameterValueException, InvalidParameterTypeException)
WAKE_PERIOD_S = 0.2  # the waker looks at the context this often [s] (~0.1 % of a core)
KEEP_SPINNING_PERIOD_S = 0.1  # with keep_spinning: the executor's longest wait between two looks [s]
STOPPED_TEXT = "stopped, node destroyed"  # logged (debug) once the node's cleanup has run
EXIT_GRACE_S = 0.6  # the exit may take this long after the main thread finished [s]
EXIT_ALARM_S = 3    # SIGALRM (default action: the kernel ends the process) this long after it [s]


def _shutdown_error(exc: BaseException) -> bool:
    """rclpy raises RCLError('context is not valid') when a signal shuts it down mid-wait."""
    return not rclpy.ok() and "context" in str(exc)


class _ShutdownWaker:
    """A thread that wakes ``executor`` once ``context`` is shut down (see the module's docstring)."""

    def __init__(self, context, executor):
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(context, executor), name="shutdown_waker",
                                        daemon=True)
        self._thread.start()

    def _run(self, context, executor) -> None:
        while not self._done.wait(WAKE_PERIOD_S):
            if not context.ok():
                try:
                    executor.wake()
                except Exception:  # noqa: BLE001 - the main thread sees the shutdown anyway
                    pass
                return

    def close(self) -> None:
        """Stop the thread (before the executor's guard condition is destroyed)."""
        self._done.set()
        self._thread.join()


class _ExitWatchdog:
    """A daemon thread that bounds the interpreter's exit (see the module's docstring). It acts
    only once the main thread has finished: run_node called in a process that goes on (a test) is
    never cut short."""

    POLL_S = 0.05

    def __init__(self, name: str, code: int):
        self._name, self._code = name, code
        threading.Thread(target=self._run, name="exit_watchdog", daemon=True).start()

    def _run(self) -> None:
        main = threading.main_thread()
        while main.is_alive():
            main.join(self.POLL_S)
        if hasattr(signal, "alarm") and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None):
            signal.alarm(EXIT_ALARM_S)
        threading.Event().wait(EXIT_GRACE_S)
        alive = [t.name for t in threading.enumerate() if t is not threading.current_thread()]
        print(f"{self._name}: still not exited {EXIT_GRACE_S:g} s after its cleanup (threads: "
              f"{', '.join(alive) or 'none'}): ending it (exit {self._code}); their stacks:",
              file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(self._code)


def _cleanup_step(step: Callable[[], object]) -> bool:
    """Run one step of the cleanup; True if it completed. An error caused by the shutdown itself,
    or a second Ctrl-C, must not skip the steps after it (anything else is raised)."""
    try:
        step()
    except KeyboardInterrupt:
        return False
    except Exception as exc:  # noqa: BLE001 - only the shutdown race is swallowed
        if not _shutdown_error(exc):
            raise
        return False
    return True


def _run_on_shutdown_callbacks(context) -> None:
    """rclpy.try_shutdown() runs the context's on_shutdown callbacks only when it shuts the context
    down itself; after a signal the context is already shut down and they would never run."""
    pending = getattr(context, "_call_on_shutdown_callbacks", None)  # rclpy has no public call
    if pending is not None:
        pending()


def _stop(name: str, node, executor, waker, context) -> None:
    """Executor, node, context, in this order; each runs even if the one before it failed."""
    try:
        try:
            if waker is not None:
                _cleanup_step(waker.close)
            if executor is not None:
                _cleanup_step(lambda: executor.shutdown(timeout_sec=1.0))
        finally:
            if node is not None:
                logger = node.get_logger()
                if _cleanup_step(node.destroy_node):
                    _cleanup_step(lambda: logger.debug(f"{name}: {STOPPED_TEXT}"))
    finally:
        _cleanup_step(rclpy.try_shutdown)
        _cleanup_step(lambda: _run_on_shutdown_callbacks(context))


def declare_read_only(node, name: str, default, description: str, bounds: tuple | None = None):
    """Declare a read-only parameter of ``node`` (with ``bounds`` (low, high) as its float or
    integer range, by the type of ``default``) and return its value."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    desc = ParameterDescriptor(description=description, read_only=True)
    if bounds is not None and isinstance(default, float):
        desc.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)]
    elif bounds is not None:
        desc.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=1)]
    node.declare_parameter(name, default, desc)
    return node.get_parameter(name).value


_TYPE_TEXT = {1: "true or false", 2: "an integer", 3: "a number", 4: "a string", 5: "a byte array",
              6: "a list of true/false", 7: "a list of integers", 8: "a list of numbers", 9: "a list of strings"}


def accepted_text(descriptor) -> str:
    """What a parameter of ``descriptor`` takes: "a number in [0.01, 1.0]", "an integer in [1, 3]", ..."""
    text = _TYPE_TEXT.get(descriptor.type, "a value of its declared type")
    for rng in (descriptor.floating_point_range or descriptor.integer_range)[:1]:
        text += f" in [{rng.from_value:g}, {rng.to_value:g}]"
    return text


def parameter_problem(node, param, checks: dict) -> str | None:
    """Why ``param`` (rclpy Parameter) cannot be set on ``node`` at run time, naming the parameter
    and what it takes; None when it can. ``checks``: name -> f(value) -> None or what is wrong."""
    from rclpy.parameter import Parameter

    name, value = param.name, param.value
    if not node.has_parameter(name):
        return f"{name} is not a parameter of {node.get_name()} (ros2 param list /{node.get_name()})"
    desc = node.describe_parameter(name)
    takes = accepted_text(desc)
    if desc.read_only:
        return f"{name} is read-only: it is given when {node.get_name()} starts (--ros-args -p {name}:=...)"
    if param.type_ is not Parameter.Type(desc.type):
        return f"{name}: {value!r} refused: it takes {takes}"
    if param.type_ is Parameter.Type.DOUBLE and not math.isfinite(value):
        return f"{name}: {value} refused: it takes {takes}"
    for rng in (desc.floating_point_range or desc.integer_range)[:1]:
        low, high = sorted((rng.from_value, rng.to_value))
        if not (low <= value <= high or math.isclose(value, low) or math.isclose(value, high)):
            return f"{name}: {value} is out of range: it takes {takes}"
    problem = checks[name](value) if name in checks else None
    return f"{name}: {value!r} refused: {problem}" if problem else None


class CheckedParameters:
    """Mixin before rclpy's Node: a run-time change of parameters (``ros2 param set``, the
    set_parameters services) is checked whole before rclpy or the node's own callbacks see it, and
    a refusal is one line that names the parameter and what it takes (rclpy's own refusal of a
    wrong type names neither; it runs before any on-set callback, hence this override of the
    method both parameter services call, and of ``set_parameters``, one by one through it). An
    integer for a number parameter is taken as that number (``ros2 param set /robot_node
    speed_scale 1``). ``PARAMETER_CHECKS``: name -> f(value) -> None or what is wrong, for what a
    range cannot say (a choice of strings, a frame name)."""

    PARAMETER_CHECKS: dict = {}

    def set_parameters_atomically(self, parameter_list):
        from rcl_interfaces.msg import SetParametersResult
        from rclpy.parameter import Parameter

        params = []
        for p in parameter_list:
            if p.type_ is Parameter.Type.INTEGER and self.has_parameter(p.name) and \
                    self.describe_parameter(p.name).type == Parameter.Type.DOUBLE.value:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            params.append(p)
        for p in params:
            problem = parameter_problem(self, p, self.PARAMETER_CHECKS)
            if problem:
                self.get_logger().warning(f"parameter refused: {problem}")
                return SetParametersResult(successful=False, reason=problem)
        return super().set_parameters_atomically(params)

    def set_parameters(self, parameter_list):
        return [self.set_parameters_atomically([p]) for p in parameter_list]


def run_node(factory: Callable[[], object], name: str, config_errors: tuple = (ValueError,),
             threads: int = 1, keep_spinning: Callable[[object], bool] | None = None,
             exit_code: Callable[[object], int] | None = None, args=None) -> int:
    rclpy.init(args=args)
    context = rclpy.get_default_context()
    node = executor = waker = None
    code = 0
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        waker = _ShutdownWaker(context, executor)
        if keep_spinning is None:
            executor.spin()
        else:
            while rclpy.ok() and keep_spinning(node):
                executor.spin_once(timeout_sec=KEEP_SPINNING_PERIOD_S)
            code = exit_code(node) if exit_code is not None else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except PARAMETER_ERRORS as exc:       # a -p or params-file value rclpy refuses (range, type)
        print(f"{name}: bad parameter: {exc}", file=sys.stderr, flush=True)
        code = 1
    except config_errors as exc:
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        code = 1
    except Exception as exc:  # noqa: BLE001 - only the shutdown race is swallowed
        if not _shutdown_error(exc):
            raise
    finally:
        _stop(name, node, executor, waker, context)
        _ExitWatchdog(name, code if sys.exc_info()[0] is None else 1)  # an error on its way up: 1
    return code
