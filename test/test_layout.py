"""The structure issue 14 set: algorithms in modules without rclpy, thin nodes."""
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PURE = ["cube_sorter_planner.cell_machine", "cube_sorter_planner.cell_events", "cube_sorter_planner.cube_ledger",
        "cube_sorter_planner.workspace", "cube_sorter_planner.planning", "cube_sorter_robot.robot_client",
        "cube_sorter_robot.motion", "cube_sorter_robot.scene", "cube_sorter_robot.cell", "cube_sorter_robot.kinematics",
        "cube_sorter_robot.transforms", "cube_sorter_vision.detection", "cube_sorter_robot.twin",
        "cube_sorter_robot.crs97_robot", "cube_sorter_planner.preflight_checks",
        "cube_sorter_planner.occlusion", "cube_sorter_planner.photo_spot"]


@pytest.mark.parametrize("module", PURE)
def test_an_algorithm_module_does_not_load_rclpy(module):
    code = f"import sys, {module}; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False", f"importing {module} loads rclpy"


def test_nodes_are_thin():
    sizes = {p.name: len(p.read_text().splitlines()) for p in SRC.glob("*/*/*_node.py")}
    assert len(sizes) == 6, sizes
    assert sizes["coordinator_node.py"] <= 200, sizes
    assert all(n <= 300 for n in sizes.values()), sizes
