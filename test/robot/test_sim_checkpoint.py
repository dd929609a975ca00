"""The simulation's checkpoints (mujoco_backend: ``checkpoint_path``): a robot_node started again
after a death resumes the world where it was at the last rest with the gripper open.

Physics runs for real here (the SimRunner thread, as fast as possible): the arm moves, a cube is
knocked about by the fingers, and the restored world must equal the one that was saved.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from cube_sorter_robot import mjcf
from cube_sorter_robot.backend import BackendError
from cube_sorter_robot.mujoco_backend import CHECKPOINT_FORMAT, MujocoBackend, MujocoSim
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.trajectory import JointLimits, Trajectory, rest_to_rest

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "config" / "scenes" / "small.yaml"


def _wait(predicate, timeout_s: float = 30.0) -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


def _move(backend: MujocoBackend, dq: np.ndarray) -> None:
    q0 = backend.commanded_positions()
    limits = JointLimits.a465(0.5)
    traj = Trajectory.build(rest_to_rest(q0, q0 + dq, limits), q0, limits)
    backend.execute(traj)
    _wait(lambda: not backend.is_moving())


@pytest.fixture()
def scene():
    return load_scene(SMALL)


def test_a_checkpoint_is_taken_at_rest_with_the_gripper_open_only(scene, tmp_path):
    path = tmp_path / "sim_checkpoint.json"
    backend = MujocoBackend(scene, real_time_factor=0.0, idle_real_time_factor=0.0, checkpoint_path=path)
    assert backend.resumed_from is None
    backend.start()
    try:
        backend.set_gripper(mjcf.GRIPPER_OPENING_MAX_M)
        _wait(lambda: backend.checkpoints_written >= 1)
        time.sleep(0.3)  # idle, as fast as possible: seconds of sim time, every rest saved
        first = json.loads(path.read_text())
        count = backend.checkpoints_written
        assert first["format"] == CHECKPOINT_FORMAT and first["scene"] == scene.name
        # closed (as on a cube): a motion and a rest, and no checkpoint
        backend.set_gripper(scene.cube_size_m - 0.002)
        _move(backend, np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0]))
        time.sleep(0.5)
        written = backend.checkpoints_written
        assert written == count and json.loads(path.read_text())["time"] == first["time"]
        # open again: the next rest is saved, with the arm where it moved to
        backend.set_gripper(mjcf.GRIPPER_OPENING_MAX_M)
        _wait(lambda: backend.checkpoints_written > written)
        saved = json.loads(path.read_text())
        assert saved["time"] > first["time"]
        assert saved["hold_q"][0] == pytest.approx(first["hold_q"][0] + 0.2, abs=1e-9)
    finally:
        backend.close()


def test_a_restarted_backend_resumes_the_saved_world(scene, tmp_path):
    path = tmp_path / "sim_checkpoint.json"
    backend = MujocoBackend(scene, real_time_factor=0.0, idle_real_time_factor=0.0, checkpoint_path=path)
    backend.start()
    try:
        backend.set_gripper(mjcf.GRIPPER_OPENING_MAX_M)
        target = backend.commanded_positions() + np.array([0.3, 0.2, -0.2, 0.0, 0.3, 0.5])
        _move(backend, target - backend.commanded_positions())
        _wait(lambda: path.exists() and np.allclose(json.loads(path.read_text())["hold_q"], target))
        backend.close()
        saved = json.loads(path.read_text())
        again = MujocoBackend(scene, real_time_factor=0.0, checkpoint_path=path)
    finally:
        backend.close()
    assert again.resumed_from == path
    assert again.sim.time_s == pytest.approx(saved["time"])
    np.testing.assert_allclose(again.sim.data.qpos, saved["qpos"], atol=1e-12)
    np.testing.assert_allclose(again.commanded_positions(), saved["hold_q"], atol=1e-12)
    assert again.gripper_target() == pytest.approx(saved["gripper_target"])
    fresh = MujocoSim(scene)
    assert np.max(np.abs(again.joint_positions() - fresh.index.arm_q(fresh.data))) > 0.25  # not the scene's start
    # and it stands: a second of physics moves neither the arm nor any cube
    before = again.sim.snapshot()
    again.sim.step(500)
    after = again.sim.snapshot()
    assert np.max(np.abs(after.q_rad - before.q_rad)) < 1e-3
    for a, b in zip(before.cubes, after.cubes):
        assert np.linalg.norm(a.position_m - b.position_m) < 5e-4, a.name


@pytest.mark.parametrize("change,expected", [
    (lambda d: d.update(scene="other"), "of scene 'other'"),
    (lambda d: d.update(cubes=d["cubes"][:-1]), "with other cubes"),
    (lambda d: d.update(qpos=d["qpos"][:-1]), "state sizes"),
    (lambda d: d.update(time=float("nan")), "not finite"),
    (lambda d: d.pop("qvel"), "missing or malformed"),
    (lambda d: d.update(format="x"), "not a simulation checkpoint"),
])
def test_a_checkpoint_of_another_world_is_refused_in_one_line(scene, tmp_path, change, expected):
    doc = MujocoSim(scene).checkpoint()
    change(doc)
    path = tmp_path / "sim_checkpoint.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(BackendError) as err:
        MujocoBackend(scene, checkpoint_path=path)
    text = str(err.value)
    assert expected in text and str(path) in text and "delete it" in text and "\n" not in text


def test_an_unreadable_checkpoint_is_refused(scene, tmp_path):
    path = tmp_path / "sim_checkpoint.json"
    path.write_text("{ not json")
    with pytest.raises(BackendError, match="cannot be read"):
        MujocoBackend(scene, checkpoint_path=path)
