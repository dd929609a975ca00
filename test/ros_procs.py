"""Nodes started for a test as users start them (`ros2 run`), each in its own process group,
and stopped as Ctrl-C stops them (SIGINT, then SIGKILL after 15 s)."""
import os
import signal
import subprocess


def start_ros2_run(args, env, log=None) -> subprocess.Popen:
    """``ros2 run *args``; its output goes to the open file ``log``, or is kept (text) for
    :func:`stop` to return."""
    out = log if log is not None else subprocess.PIPE
    return subprocess.Popen(["ros2", "run", *args], env=env, stdout=out, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, text=log is None, start_new_session=True)


def stop(proc: subprocess.Popen) -> str:
    """Stop the process group of ``proc``; its kept output ("" when it went to a log)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.stdout.read() if proc.stdout else ""
