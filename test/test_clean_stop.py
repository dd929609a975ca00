"""Every node stops within 2 s of SIGTERM or SIGINT, exit 0, its cleanup run (issue 15, item 5).

The nodes are started as sort_cubes.sh starts them, through scripts/bench_stop.py's ``stop_cycle``
(``ros2 run <pkg> <exe> --ros-args --params-file config/params/<node>.yaml``, a process group of
their own, the node's logger at debug level) and signalled once they have logged their first
line. "Cleanup run" is the line run_node logs once the node's destroy_node has returned.

The last test recreates the hang itself: rclpy's signal thread wakes the executors (a guard
condition) before it calls rcl_shutdown; a timer-less node whose executor looks at the context in
between used to wait in rcl_wait for ever. The probe below widens that gap (thousands of signal
guard conditions registered after the executor's, each triggered before rcl_shutdown).

The exit watchdog's test holds the interpreter's exit itself, as the rare robot_node hang did
(its cleanup logged, the process still there): a non-daemon thread that never ends.
"""
import runpy
import signal
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 2.0

NODE_CASES = [("planner_node", signal.SIGTERM), ("planner_node", signal.SIGINT), ("planner_node", signal.SIGTERM),
              ("coordinator_node", signal.SIGINT), ("coordinator_node", signal.SIGTERM),
              ("coordinator_node", signal.SIGINT), ("robot_node", signal.SIGTERM),
              ("twin_world_node", signal.SIGTERM)]

PROBE_SOURCE = r'''
import sys

from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition

from cube_sorter_robot.node_main import run_node


class RaceProbe(Node):
    """No timer once up; many signal guard conditions triggered after the executor's."""

    def __init__(self):
        super().__init__("race_probe")
        self.widening = []
        self._once = self.create_timer(0.05, self._widen)

    def _widen(self):
        self.destroy_timer(self._once)
        self.widening = [SignalHandlerGuardCondition() for _ in range(20000)]
        self.get_logger().info("up, no timer left")


sys.exit(run_node(RaceProbe, "race_probe"))
'''


@pytest.fixture(scope="module")
def bench():
    """scripts/bench_stop.py's functions (run as a module, not as the script)."""
    return SimpleNamespace(**runpy.run_path(str(ROOT / "scripts" / "bench_stop.py"), run_name="bench_stop"))


def _check(result: dict, log_path: Path) -> None:
    log = log_path.read_text(errors="replace")[-3000:]
    assert result["up"], f"never logged a line:\n{log}"
    assert result["exit_s"] is not None and result["exit_s"] <= LIMIT_S, f"{result}\n{log}"
    assert result["returncode"] == 0, f"{result}\n{log}"
    assert result["cleanup_line"], f"destroy_node did not complete:\n{log}"
    assert not result["traceback"] and not result["leftovers"], f"{result}\n{log}"


@pytest.mark.slow
@pytest.mark.parametrize("node,sig", NODE_CASES, ids=[f"{n}-{s.name}" for n, s in NODE_CASES])
def test_node_stops_within_2_s(bench, ros_env, tmp_path, node, sig):
    log_path = tmp_path / f"{node}.log"
    _check(bench.stop_cycle(node, sig, ros_env, log_path, kill_after_s=5.0), log_path)


@pytest.mark.slow
@pytest.mark.parametrize("sig,sigint_ignored", [(signal.SIGTERM, False), (signal.SIGTERM, False),
                                                (signal.SIGINT, True)],
                         ids=["SIGTERM", "SIGTERM-again", "SIGINT-as-background-job"])
def test_stops_when_the_wake_up_comes_before_rcl_shutdown(bench, ros_env, tmp_path, python_exe, sig,
                                                          sigint_ignored):
    script = tmp_path / "race_probe.py"
    script.write_text(PROBE_SOURCE, encoding="utf-8")
    log_path = tmp_path / "race_probe.log"
    command = [python_exe, str(script), "--ros-args", "--log-level", "race_probe:=debug"]
    result = bench.stop_cycle("race_probe", sig, ros_env, log_path, command=command, settle_s=0.3,
                              kill_after_s=5.0, sigint_ignored=sigint_ignored)
    _check(result, log_path)


HELD_EXIT_SOURCE = r'''
import sys
import threading

from rclpy.node import Node

from cube_sorter_robot.node_main import run_node


class HeldExit(Node):
    """A node whose process cannot exit by itself: a non-daemon thread that waits for ever."""

    def __init__(self):
        super().__init__("held_exit")
        threading.Thread(target=threading.Event().wait, name="never_ends", daemon=False).start()
        self.get_logger().info("up, with a thread that never ends")


sys.exit(run_node(HeldExit, "held_exit"))
'''


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_held_exit_is_ended_with_the_stacks_shown(bench, ros_env, tmp_path, python_exe, sig):
    script = tmp_path / "held_exit.py"
    script.write_text(HELD_EXIT_SOURCE, encoding="utf-8")
    log_path = tmp_path / "held_exit.log"
    command = [python_exe, str(script), "--ros-args", "--log-level", "held_exit:=debug"]
    result = bench.stop_cycle("held_exit", sig, ros_env, log_path, command=command, settle_s=0.3,
                              kill_after_s=5.0)
    _check(result, log_path)
    log = log_path.read_text(errors="replace")
    assert "still not exited" in log and "never_ends" in log, log[-3000:]
