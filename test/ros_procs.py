"""Nodes started for a test as users start them (`ros2 run`), each in its own process group,
and stopped as Ctrl-C stops them (SIGINT, then SIGKILL after 15 s)."""
import contextlib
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


@contextlib.contextmanager
def ros2_nodes(nodes: dict, env, log_dir):
    """Start ``ros2 run *args`` for each ``name: args`` of ``nodes``, its output in
    ``log_dir/name.log``; stop them all at the end. Yields a function that returns the last
    2000 characters of every log (for an assertion's message)."""
    from pathlib import Path

    paths = {name: Path(log_dir) / f"{name}.log" for name in nodes}
    logs = {name: open(path, "w") for name, path in paths.items()}
    procs = []
    try:
        for name, args in nodes.items():
            procs.append(start_ros2_run(args, env, logs[name]))
        yield lambda: "\n".join(f"--- {name}.log\n{path.read_text()[-2000:]}" for name, path in paths.items())
    finally:
        for proc in procs:
            stop(proc)
        for log in logs.values():
            log.close()
