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
"""
from __future__ import annotations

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
    return code
