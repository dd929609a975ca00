#!/usr/bin/env python3
"""How fast every cube_sorter node stops on SIGTERM / SIGINT (issue 15, item 5).

    . scripts/env.sh
    python scripts/bench_stop.py                      # 100 cycles of every node
    python scripts/bench_stop.py --cycles 20 --nodes planner_node coordinator_node

Each cycle starts one node as sort_cubes.sh does (``ros2 run <pkg> <exe> --ros-args --params-file
config/params/<node>.yaml``, a process group of its own), waits for its first log line, sends it
SIGTERM or SIGINT (alternating, to the whole group) and measures the time until the process has
exited. A node still alive ``--kill-after`` seconds (10) after the signal is SIGKILLed and counted,
as is anything else left in its process group. The node runs with its logger at debug level, so
the line ``run_node`` logs once the node is destroyed ("... stopped, node destroyed") shows that its
cleanup ran. It prints numbers, it judges nothing; ``--json`` keeps every cycle.

A cycle whose exit run_node's watchdog had to end (the process still there after its cleanup,
node_main._ExitWatchdog) is counted as "forced" and its log kept: it exited in time, but only
because it was made to.

The logs of cycles that went wrong (slow, killed, a non-zero exit, a traceback, no cleanup line)
are kept in ``--log-dir``; with ``--gdb`` the native stacks of a node that has not exited after
``--slow`` seconds are appended to its log first. ``--sigint-ignored`` starts the nodes with SIGINT
ignored, as sort_cubes.sh's background jobs are: SIGINT then takes the path SIGTERM takes (no
KeyboardInterrupt, only rclpy's handler).
"""
from __future__ import annotations

import argparse
import json
import os
import select
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from cube_sorter_robot.node_main import STOPPED_TEXT  # what run_node logs (debug) after destroy_node

FORCED_TEXT = "still not exited"  # what run_node's exit watchdog prints before it ends the process

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "config" / "params"

# node: (package, executable, arguments after the params file)
NODES = {
    "robot_node": ("cube_sorter_robot", "robot_node", []),
    "camera_node": ("cube_sorter_vision", "camera_node", ["-p", "backend:=sim"]),
    "marker_detector_node": ("cube_sorter_vision", "marker_detector_node", []),
    "planner_node": ("cube_sorter_planner", "planner_node", []),
    "coordinator_node": ("cube_sorter_planner", "coordinator_node", []),
    "twin_world_node": ("cube_sorter_robot", "twin_world_node", []),
}
SIGNALS = (signal.SIGTERM, signal.SIGINT)


def node_command(node: str) -> list[str]:
    package, executable, extra = NODES[node]
    return ["ros2", "run", package, executable, "--ros-args", "--params-file", str(PARAMS / f"{node}.yaml"),
            *extra, "--log-level", f"{node}:=debug"]


def node_env(domain: int | None = None) -> dict:
    """This environment for a node process: loopback DDS always, ``domain`` when given."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("MUJOCO_GL", "egl")
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    return env


def _wait_exit(pidfd: int, timeout_s: float) -> bool:
    """True once the process behind ``pidfd`` has exited, False after ``timeout_s``."""
    poller = select.poll()
    poller.register(pidfd, select.POLLIN)
    return bool(poller.poll(max(0, int(timeout_s * 1000))))


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _native_stacks(pid: int) -> str:
    if shutil.which("gdb") is None:
        return "(no gdb)\n"
    out = subprocess.run(["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt"],
                         capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    return out.stdout[-20000:] + out.stderr[-2000:]


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def stop_cycle(node: str, sig: signal.Signals, env: dict, log_path: Path, command: list[str] | None = None,
               up_timeout_s: float = 90.0, settle_s: float = 0.2, slow_s: float = 2.0,
               kill_after_s: float = 10.0, gdb: bool = False, sigint_ignored: bool = False) -> dict:
    """Start ``node`` (``command``, else :func:`node_command`), wait for its first log line and
    ``settle_s``, send ``sig`` to its process group; what happened. ``sigint_ignored``: start it
    with SIGINT ignored, as a non-interactive shell starts a background job (sort_cubes.sh's ``&``)."""
    result = {"node": node, "signal": sig.name, "up": False, "up_s": None, "exit_s": None,
              "returncode": None, "killed": False, "leftovers": 0, "cleanup_line": False,
              "traceback": False, "forced": False}
    mark = f"[{node}]: "
    with open(log_path, "w") as log:
        t_start = time.monotonic()
        proc = subprocess.Popen(command or node_command(node), env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, cwd=ROOT,
                                preexec_fn=_ignore_sigint if sigint_ignored else None)
    pidfd = os.pidfd_open(proc.pid)
    try:
        while time.monotonic() - t_start < up_timeout_s:
            if mark in log_path.read_text(errors="replace"):
                result["up"] = True
                result["up_s"] = time.monotonic() - t_start
                break
            if _wait_exit(pidfd, 0.02):
                break
        if result["up"] and settle_s > 0 and _wait_exit(pidfd, settle_s):
            result["up"] = False  # it ended by itself before the signal
        if result["up"]:
            t_sig = time.monotonic()
            os.killpg(proc.pid, sig)
            exited = _wait_exit(pidfd, slow_s)
            if not exited and gdb:
                with open(log_path, "a") as log:
                    log.write(f"\n=== not exited {slow_s} s after {sig.name}: native stacks ===\n")
                    log.write(_native_stacks(proc.pid))
            if not exited:
                exited = _wait_exit(pidfd, max(0.0, kill_after_s - (time.monotonic() - t_sig)))
            if exited:
                result["exit_s"] = time.monotonic() - t_sig
            else:
                os.killpg(proc.pid, signal.SIGKILL)
                result["killed"] = True
        elif proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # never came up: not a stop measurement
            result["killed"] = True
        result["returncode"] = proc.wait()
        if _group_alive(proc.pid):  # something the node started outlived it
            result["leftovers"] = 1
            os.killpg(proc.pid, signal.SIGKILL)
    finally:
        os.close(pidfd)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log_path.read_text(errors="replace")
    result["cleanup_line"] = STOPPED_TEXT in text
    result["traceback"] = "Traceback" in text
    result["forced"] = FORCED_TEXT in text
    return result


def went_wrong(r: dict, slow_s: float) -> bool:
    return (not r["up"] or r["killed"] or r["leftovers"] or r["returncode"] != 0 or r["traceback"]
            or r.get("forced") or not r["cleanup_line"] or r["exit_s"] is None or r["exit_s"] > slow_s)


def summary(node: str, results: list[dict], slow_s: float) -> dict:
    stopped = [r for r in results if r["up"]]
    times = [r["exit_s"] for r in stopped if r["exit_s"] is not None]
    per_signal = {}
    for sig in SIGNALS:
        mine = [r for r in stopped if r["signal"] == sig.name]
        per_signal[sig.name] = (sum(1 for r in mine if r["exit_s"] is not None and r["exit_s"] <= slow_s), len(mine))
    return {
        "node": node,
        "cycles": len(results),
        "up": len(stopped),
        "within": sum(1 for t in times if t <= slow_s),
        "median_s": statistics.median(times) if times else None,
        "max_s": max(times) if times else None,
        "exit_codes": dict(sorted(Counter(r["returncode"] for r in stopped).items())),
        "cleanup_lines": sum(1 for r in stopped if r["cleanup_line"]),
        "tracebacks": sum(1 for r in results if r["traceback"]),
        "forced": sum(1 for r in results if r.get("forced")),
        "killed": sum(1 for r in stopped if r["killed"]),
        "leftovers": sum(r["leftovers"] for r in results),
        "per_signal": per_signal,
        "median_up_s": statistics.median([r["up_s"] for r in stopped]) if stopped else None,
    }


def _seconds(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def print_table(rows: list[dict], slow_s: float) -> None:
    head = (f"{'node':<22}{'cycles':>7}{'up':>5}{f'<={slow_s:g}s':>7}{'median s':>10}{'max s':>9}"
            f"{'killed':>8}{'left':>6}{'cleanup':>9}{'tb':>4}{'forced':>7}  exit codes / per signal (<=, of)")
    print(head)
    print("-" * len(head))
    for s in rows:
        sig = " ".join(f"{name}:{ok}/{n}" for name, (ok, n) in s["per_signal"].items())
        codes = ",".join(f"{code}x{n}" for code, n in s["exit_codes"].items())
        print(f"{s['node']:<22}{s['cycles']:>7}{s['up']:>5}{s['within']:>7}{_seconds(s['median_s']):>10}"
              f"{_seconds(s['max_s']):>9}{s['killed']:>8}{s['leftovers']:>6}{s['cleanup_lines']:>9}"
              f"{s['tracebacks']:>4}{s['forced']:>7}  {codes}  {sig}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=100, help="start/stop cycles per node (100)")
    parser.add_argument("--nodes", nargs="+", choices=list(NODES), default=list(NODES), metavar="NODE",
                        help=f"nodes to measure (all): {' '.join(NODES)}")
    parser.add_argument("--domain", type=int, default=155, help="ROS_DOMAIN_ID of the nodes (155)")
    parser.add_argument("--settle", type=float, default=0.2,
                        help="seconds between the node's first log line and the signal (0.2)")
    parser.add_argument("--slow", type=float, default=2.0, help="an exit later than this is counted as slow (2)")
    parser.add_argument("--kill-after", type=float, default=10.0, help="SIGKILL a node alive this long (10)")
    parser.add_argument("--up-timeout", type=float, default=90.0, help="seconds a node may take to start (90)")
    parser.add_argument("--log-dir", type=Path, default=None,
                        help="keep the logs of the cycles that went wrong here (default: a new temp dir)")
    parser.add_argument("--gdb", action="store_true", help="append the native stacks of a slow node to its log")
    parser.add_argument("--sigint-ignored", action="store_true",
                        help="start the nodes with SIGINT ignored, as sort_cubes.sh's background jobs are")
    parser.add_argument("--json", type=Path, default=None, help="write every cycle and the summary here")
    args = parser.parse_args(argv)

    if shutil.which("ros2") is None:
        print("bench_stop.py: no ros2 on PATH; source scripts/env.sh first", file=sys.stderr)
        return 1
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="bench_stop_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    env = node_env(args.domain)
    print(f"bench_stop: {args.cycles} cycles per node, ROS_DOMAIN_ID={args.domain}, "
          f"signal {args.settle:g} s after the first log line"
          f"{', SIGINT ignored at start' if args.sigint_ignored else ''}; kept logs in {log_dir}", flush=True)
    rows, cycles = [], []
    for node in args.nodes:
        results = []
        for i in range(args.cycles):
            sig = SIGNALS[i % len(SIGNALS)]
            log_path = log_dir / f"{node}_{i:03d}_{sig.name}.log"
            r = stop_cycle(node, sig, env, log_path, up_timeout_s=args.up_timeout, settle_s=args.settle,
                           slow_s=args.slow, kill_after_s=args.kill_after, gdb=args.gdb,
                           sigint_ignored=args.sigint_ignored)
            results.append(r)
            if went_wrong(r, args.slow):
                print(f"  {node} #{i} {sig.name}: up={r['up']} exit_s={_seconds(r['exit_s'])} "
                      f"rc={r['returncode']} killed={r['killed']} cleanup={r['cleanup_line']} "
                      f"traceback={r['traceback']} forced={r['forced']} -> {log_path}", flush=True)
            else:
                log_path.unlink()
        s = summary(node, results, args.slow)
        print(f"{node}: {s['within']}/{s['up']} within {args.slow:g} s, median {_seconds(s['median_s'])} s, "
              f"max {_seconds(s['max_s'])} s (start {_seconds(s['median_up_s'])} s)", flush=True)
        rows.append(s)
        cycles.extend(results)
    print()
    print_table(rows, args.slow)
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": rows, "cycles": cycles}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
