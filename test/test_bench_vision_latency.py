"""scripts/bench_vision_latency.py as a user runs it: a few frames through a real
marker_detector_node process; every frame answered, the JSON complete, the child gone.
Timings are not judged here (benchmarks measure, tests assert behaviour)."""
import json
import os
import subprocess
import sys

import pytest

SCRIPT = "scripts/bench_vision_latency.py"


@pytest.mark.slow
def test_every_frame_answered_across_processes(repo_root, ros_env, tmp_path):
    out = tmp_path / "latency.json"
    run = subprocess.run([sys.executable, SCRIPT, "--frames", "3", "--scenes", "1", "--cubes", "10",
                          "--layers", "4", "--json", str(out)],
                         cwd=repo_root, env=ros_env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(out.read_text())
    assert report["image_size"] == [1920, 1200] and report["reliable"] is True
    assert report["detector_exit_status"] == 0
    assert "detector_processing_time" in report  # the node's frame_log, or "not exposed"
    with pytest.raises(ProcessLookupError):
        os.kill(report["detector_pid"], 0)
    assert set(report["results"]) == {"mono8", "bgr8"}
    for result in report["results"].values():
        assert result["frames"] == 3 and result["answered"] == 3 and result["missing"] == []
        assert result["marker_count_mismatches"] == []
        for stats in (result["latency_ms"], result["in_process_ms"]["callback_path"],
                      result["in_process_ms"]["detect_frame"]):
            assert set(stats) >= {"median", "p95", "max"} and stats["median"] > 0
        assert [f["index"] for f in result["per_frame"]] == [0, 1, 2]
        if result["node_ms"] is not None:  # a node with frame_log: every frame found in it
            assert result["node_ms"]["frames"] == 3
        assert all(f["markers"] == f["markers_in_process"] > 0 for f in result["per_frame"])
    assert "latency ms" in run.stdout and "mono8" in run.stdout and "bgr8" in run.stdout


def test_bad_cpu_is_refused(repo_root, ros_env):
    run = subprocess.run([sys.executable, SCRIPT, "--taskset", "4096"], cwd=repo_root, env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "CPU 4096 is not one of this process's CPUs" in run.stderr
