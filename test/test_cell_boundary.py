"""Only the simulator and the judges know where cubes and boxes stand (spec.md, "The cell and
the world"): a static check of the sources, fast.

Every module under src/ that reads a scene file (load_scene, scene_from_dict, a scene_file
parameter, MujocoBackend.from_scene_file, default_scene_file) or takes positions from a Scene
(``scene.boxes``, ``scene.cubes``, ``Obstacles.from_scene``) must be in ALLOWED, with the reason;
and scripts/sort_cubes.sh gives a scene only to robot_node and camera_node, the cell file to the
others. The system test that shows it in a run is test_system.py's boxes-elsewhere scene.
"""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

#: Reading a scene's world (a file, or a Scene's cubes and boxes).
WORLD = re.compile(r"\b(load_scene|scene_from_dict|scene_file|default_scene_file|from_scene_file)\b"
                   r"|\bscene\.(boxes|cubes)\b|\bObstacles\.from_scene\b|\bdef from_scene\(cls, scene, exclude")

ALLOWED = {
    # the scene package itself
    "cube_sorter_robot/cube_sorter_robot/scene/": "the scene model, its files and validation",
    # the simulator: robot_node's mujoco backend, camera_node's sim backend
    "cube_sorter_robot/cube_sorter_robot/mujoco_backend.py": "the simulator",
    "cube_sorter_robot/cube_sorter_robot/mjcf.py": "the simulator's world model",
    "cube_sorter_robot/cube_sorter_robot/robot_node.py": "its scene_file parameter feeds the mujoco backend only",
    "cube_sorter_vision/cube_sorter_vision/camera_node.py": "its scene_file parameter feeds the sim backend only",
    "cube_sorter_vision/cube_sorter_vision/sim_camera.py": "the sim camera renders the scene",
    "cube_sorter_robot/cube_sorter_robot/twin_world_node.py": "the digital twin's world: the simulator of --twin",
    "cube_sorter_robot/cube_sorter_robot/twin.py": "the digital twin's world model (emulator + MuJoCo)",
    "cube_sorter_robot/cube_sorter_robot/files.py": "defines default_scene_file (for the simulator's nodes)",
    # the judges
    "cube_sorter_robot/cube_sorter_robot/outcome.py": "judges a run against the scene",
    "cube_sorter_robot/cube_sorter_robot/motion/obstacles.py": "Obstacles.from_scene: for benchmarks and tests "
                                                              "(a scene's truth as obstacles), used by no node",
    # calibration tools (not nodes of the main job): a simulated run renders the scene; --scene
    # and --truth compare with it
    "cube_sorter_vision/cube_sorter_vision/calibrate_camera.py": "renders simulated board images from a scene",
    "cube_sorter_vision/cube_sorter_vision/calibrate_hand_eye.py": "tool: --scene gives sizes and the sim run",
    "cube_sorter_vision/cube_sorter_vision/hand_eye_run_sim.py": "tool: the simulated hand-eye run",
    "cube_sorter_vision/cube_sorter_vision/hand_eye_run_live.py": "tool: compares with the scene's true cubes",
    "cube_sorter_vision/cube_sorter_vision/verify_calibration.py": "tool: --scene and --truth are given by hand; "
                                                                   "by default it reads the detector's cell_file",
}


def _allowed(rel: str) -> bool:
    return any(rel == key or (key.endswith("/") and rel.startswith(key)) for key in ALLOWED)


def test_no_module_but_the_simulator_and_the_judges_reads_a_scene():
    offenders = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if _allowed(rel):
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if WORLD.search(line):
                offenders.append(f"src/{rel}:{number}: {line.strip()}")
    assert not offenders, ("these read where cubes or boxes stand, which only the simulator and the judges may "
                           "(read a cell file, see what the camera saw):\n" + "\n".join(offenders))


def test_the_check_finds_a_scene_read_where_it_is_not_allowed():
    # the pattern catches each way in (a check that matched nothing would pass for nothing)
    for line in ("scene = load_scene(path)", 'p("scene_file", "")', "for b in scene.boxes:",
                 "MujocoBackend.from_scene_file(f)", "Obstacles.from_scene(s)", "default_scene_file()"):
        assert WORLD.search(line), line
    for line in ("cell = load_cell(path)", 'p("cell_file", "")', "MarkerDetector.from_scene(cell, T, k)"):
        assert not WORLD.search(line), line
    assert all((SRC / key).exists() for key in ALLOWED), "ALLOWED names a file that is gone"


def _starts(script: str) -> dict[str, str]:
    """sort_cubes.sh's ``start NAME ...`` command lines (continuations joined), by NAME."""
    joined = script.replace("\\\n", " ")
    starts: dict = {}
    for m in re.finditer(r"^\s*start (\w+) .*$", joined, re.MULTILINE):
        starts.setdefault(m.group(1), []).append(m.group(0))
    return starts


def test_sort_cubes_gives_the_scene_to_the_simulator_only_and_the_cell_to_the_others():
    script = (ROOT / "scripts" / "sort_cubes.sh").read_text()
    starts = _starts(script)
    assert set(starts) == {"twin", "robot", "camera", "detector", "planner", "coordinator"}
    for name in ("twin", "robot", "camera"):
        for line in starts[name]:
            # the simulator gets the scene; --twin's and --real's robot_node (crs97) and --real's camera nothing of it
            real = "backend:=crs97" in line or "backend:=\"$CAMERA\"" in line
            assert ("scene_file:=" in line) != real and "cell_file:=" not in line, line
    for name in ("detector", "planner", "coordinator"):
        [line] = starts[name]
        assert "cell_file:=\"$CELL\"" in line and "scene_file" not in line and "hand_eye_file" not in line, line
    # the run's cell file is the scene's cell part (make_cell.py keeps no cube or box)
    assert re.search(r'make_cell\.py" --scene "\$SCENE" --camera-info "\$INFO" --hand-eye "\$HANDEYE" '
                     r'--out "\$CELL"', script)
