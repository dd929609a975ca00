"""scripts/sort_cubes.sh as a user meets it: its options, its verdicts, its supervision (issue 15).

- A bad option value is refused before anything is set up or started: exit 2, one line naming
  the option (no ROS needed).
- A report directory that holds an earlier run keeps that run under previous-<time>/ and the new
  run judges only what it wrote itself: a run that cannot finish is never a SUCCESS.
- A node killed mid-run is named, restarted with the same command line, and the run still ends
  with every cube in its box.
"""
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "sort_cubes.sh"

BAD_VALUES = [
    ("--timeout", "abc"), ("--timeout", "0"), ("--timeout", "-5"), ("--timeout", "1e3"), ("--timeout", ""),
    ("--respawn", "x"), ("--respawn", "-1"), ("--respawn", "2.5"),
    ("--seed", "abc"), ("--seed", "1.5"),
    ("--random", "many"), ("--random", "-3"),
    ("--layers", "0"), ("--layers", "two"),
    ("--restart-coordinator-after", "soon"),
]


@pytest.mark.parametrize("option,value", BAD_VALUES, ids=[f"{o}={v or 'empty'}" for o, v in BAD_VALUES])
def test_a_bad_option_value_is_refused_in_one_line_before_anything_starts(option, value, tmp_path):
    report = tmp_path / "report"
    run = subprocess.run([str(SCRIPT), option, value, "--report", str(report)], capture_output=True,
                         text=True, timeout=30)
    assert run.returncode == 2, run.stdout + run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0], run.stderr
    assert run.stdout == "" and not report.exists(), "something was set up before the options were checked"


def test_the_usage_names_the_supervision_and_the_endings():
    run = subprocess.run([str(SCRIPT), "--help"], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0
    for word in ("--respawn", "previous-", "node_died", "interrupted", "timeout"):
        assert word in run.stdout, word


def _node_pids(exe: str, marker: str) -> list[int]:
    """Pids of the processes whose command line holds ``exe`` and ``marker`` (this run's report)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in args]
        if any(w.endswith("/" + exe) or w == exe for w in words) and any(marker in w for w in words):
            pids.append(int(entry.name))
    return pids


@pytest.mark.slow
def test_a_reused_report_directory_is_never_judged_by_its_old_files(tmp_path, ros_env):
    """The old run said SUCCESS; the new one stops at its --timeout long before the default scene's
    18 cubes are sorted: no SUCCESS printed, verdict.json says how it ended, the old files kept."""
    report = tmp_path / "report"
    report.mkdir()
    old_verdict = {"success": True, "sorted": 18, "total": 18, "message": "all 18 reachable cubes are in their boxes"}
    (report / "verdict.json").write_text(json.dumps(old_verdict))
    (report / "run_report.json").write_text(json.dumps({"final_state": "DONE", "counts": {"sorted": 18}}))
    (report / "log_coordinator.txt").write_text("[INFO] [1.0] [coordinator_node]: [DONE] every cube sorted\n")
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(SCRIPT), "--report", str(report), "--timeout", "5"], env=env, capture_output=True,
                         text=True, timeout=180)
    out = run.stdout + run.stderr
    assert run.returncode != 0, out[-3000:]
    assert "verdict: SUCCESS" not in out, out[-3000:]
    assert "verdict: FAILURE (timeout" in run.stdout, out[-3000:]
    verdict = json.loads((report / "verdict.json").read_text())
    assert verdict["success"] is False and verdict["ending"] == "timeout", verdict
    if verdict["ground_truth"]:   # robot_node was up in time to say where the cubes are
        assert verdict["sorted"] < verdict["total"] == 18, verdict
    previous = sorted(report.glob("previous-*"))
    assert len(previous) == 1, list(report.iterdir())
    assert json.loads((previous[0] / "verdict.json").read_text()) == old_verdict
    assert (previous[0] / "run_report.json").exists() and (previous[0] / "log_coordinator.txt").exists()
    assert f"moved to {previous[0]}/" in run.stdout
    rr = json.loads((report / "run_report.json").read_text())   # this run's: stopped before the end
    assert rr["final_state"] == "INTERRUPTED", rr.get("final_state")


@pytest.mark.slow
def test_a_detector_killed_mid_run_is_restarted_and_the_run_still_sorts_every_cube(tmp_path, ros_env):
    report = tmp_path / "report"
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    proc = subprocess.Popen([str(SCRIPT), "--scene", str(ROOT / "config/scenes/small.yaml"), "--report", str(report),
                             "--timeout", "200"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    guard = threading.Timer(300, lambda: os.killpg(proc.pid, signal.SIGTERM))
    guard.start()
    lines, killed = [], []
    try:
        for line in proc.stdout:
            lines.append(line)
            if not killed and "placed in box" in line:   # one cube in: the run is under way
                deadline = time.monotonic() + 5
                while not killed and time.monotonic() < deadline:
                    killed = _node_pids("marker_detector_node", f"frame_log:={report}/detections.jsonl")
                    time.sleep(0.1)
                assert len(killed) == 1, killed
                os.kill(killed[0], signal.SIGKILL)
        rc = proc.wait(timeout=60)
    finally:
        guard.cancel()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    out = "".join(lines)
    assert killed, "no cube was placed before the end:\n" + out[-3000:]
    assert "marker_detector_node died (exit status 137, SIGKILL): restarting it (1 of --respawn 3)" in out, out[-3000:]
    assert rc == 0 and "verdict: SUCCESS" in out, out[-3000:]
    verdict = json.loads((report / "verdict.json").read_text())
    assert verdict["success"] and verdict["ending"] == "done", verdict
    assert verdict["sorted"] == verdict["total"] == 5 and verdict["restarts"]["marker_detector_node"] == 1, verdict
    assert "restart 1 of marker_detector_node" in (report / "log_detector.txt").read_text()


@pytest.mark.parametrize("args,named", [
    (["--real", "--scene", "config/scenes/small.yaml"], "--scene"), (["--real", "--twin"], "--twin"),
    (["--real", "--calibrate"], "--calibrate"), (["--tty", "/dev/ttyUSB0"], "--tty"), (["--yes"], "--yes"),
    (["--real", "--camera", "gige"], "--camera"), (["--real", "--cell", "/nonexistent/cell.yaml"], "cell file"),
    (["--cell", "config/cell.yaml"], "--cell")])
def test_real_cell_options_that_do_not_go_together_are_refused_before_anything_starts(args, named, tmp_path):
    report = tmp_path / "report"
    run = subprocess.run([str(SCRIPT), *args, "--report", str(report)], capture_output=True, text=True, timeout=30,
                         cwd=SCRIPT.parents[1])
    assert run.returncode == 2, run.stdout + run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], run.stderr
    assert not report.exists()
