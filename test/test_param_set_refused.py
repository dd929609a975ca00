"""`ros2 param set` of a bad value at run time is refused in one line that names the parameter and
what it takes (node_main.CheckedParameters, shared by every node), as a user would try it."""
import subprocess
import time

import pytest
from ros_procs import start_ros2_run, stop


def _param_set(node, name, value, env):
    return subprocess.run(["ros2", "param", "set", node, name, value], env=env, capture_output=True, text=True,
                          timeout=60)


def _param_get(node, name, env):
    return subprocess.run(["ros2", "param", "get", node, name], env=env, capture_output=True, text=True,
                          timeout=60).stdout


def _wait_for(node, env, timeout_s=60.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        out = subprocess.run(["ros2", "param", "list", node], env=env, capture_output=True, text=True, timeout=60)
        if out.returncode == 0 and out.stdout.strip():
            return
        time.sleep(0.5)
    raise AssertionError(f"{node} did not come up")


@pytest.mark.parametrize("name, value, named", [
    ("slot_layers", "7", "slot_layers: 7 is out of range: it takes an integer in [1, 3]"),
    ("sorted_distance_m", "abc", "sorted_distance_m: 'abc' refused: it takes a number in [0, 1]"),
    ("sorted_distance_m", ".nan", "sorted_distance_m: nan refused: it takes a number in [0, 1]"),
    ("order_metric", "fastest", "order_metric: 'fastest' refused: it takes one of row_sum, nearest_to_robot"),
    ("cell_file", "x.yaml", "cell_file is read-only"),
])
def test_planner_node_refuses_a_bad_value_naming_the_parameter_and_its_range(ros_env, repo_root, name, value,
                                                                           named, request):
    proc = request.getfixturevalue("planner")
    out = _param_set("/planner_node", name, value, ros_env)
    assert out.returncode == 1, out.stdout + out.stderr
    text = (out.stdout + out.stderr).strip()
    assert named in text and len(text.splitlines()) == 1 and "Traceback" not in text, text
    assert proc.poll() is None


def test_planner_node_takes_a_good_value_and_an_integer_for_a_number(ros_env, planner):
    assert _param_set("/planner_node", "slot_layers", "2", ros_env).returncode == 0
    assert "2" in _param_get("/planner_node", "slot_layers", ros_env)
    out = _param_set("/planner_node", "sorted_distance_m", "1", ros_env)   # an integer: taken as 1.0
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1.0" in _param_get("/planner_node", "sorted_distance_m", ros_env)


def test_twin_world_node_refuses_a_change_of_its_read_only_parameters(ros_env, repo_root, tmp_path):
    proc = start_ros2_run(["cube_sorter_robot", "twin_world_node", "--ros-args", "-p",
                           f"scene_file:={repo_root / 'config/scenes/small.yaml'}", "-p",
                           f"tty_link:={tmp_path / 'mars_tty'}"], ros_env)
    try:
        _wait_for("/twin_world_node", ros_env)
        for name, value in (("time_scale", "2.0"), ("time_scale", "abc"), ("viewer", "true")):
            out = _param_set("/twin_world_node", name, value, ros_env)
            text = (out.stdout + out.stderr).strip()
            assert out.returncode == 1 and f"{name} is read-only" in text and len(text.splitlines()) == 1, text
        assert "4.0" in _param_get("/twin_world_node", "time_scale", ros_env)
        assert proc.poll() is None
    finally:
        log = stop(proc)
    assert "Traceback" not in log, log


@pytest.fixture(scope="module")
def planner(repo_root_module, ros_env_module):
    proc = start_ros2_run(["cube_sorter_planner", "planner_node", "--ros-args", "-p",
                           f"cell_file:={repo_root_module / 'config/cell.yaml'}"], ros_env_module)
    try:
        _wait_for("/planner_node", ros_env_module)
        yield proc
    finally:
        log = stop(proc)
        assert "Traceback" not in log, log


@pytest.fixture(scope="module")
def repo_root_module():
    from pathlib import Path

    return Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ros_env_module():
    import os

    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env
