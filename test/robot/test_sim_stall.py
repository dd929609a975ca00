"""A trajectory that a contact stops short of its end (mujoco_backend.MujocoSim): once it has
ended (SETTLE_TIMEOUT_S after its duration) the servo holds the arm where it stands instead of
pushing on toward the end, so the arm stays where joint_states say it is and a move planned from
there is accepted. Real physics: the hand driven into the table.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cube_sorter_robot import mjcf
from cube_sorter_robot.kinematics import CrsKinematics, Tool
from cube_sorter_robot.mujoco_backend import STALLED_RAD, MujocoSim
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.trajectory import JointLimits, Trajectory, rest_to_rest

ROOT = Path(__file__).resolve().parents[2]


def test_a_motion_stalled_on_the_table_holds_where_the_arm_stands():
    sim = MujocoSim(load_scene(ROOT / "config" / "scenes" / "small.yaml"))
    kin = CrsKinematics(tool=Tool.from_offset(mjcf.TCP_OFFSET_M))
    q0 = sim.index.arm_q(sim.data)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])          # pointing down
    T[:3, 3] = (0.45, 0.25, -0.03)                  # 3 cm into the table, clear of cubes and boxes
    q1 = kin.nearest_solution(kin.ik_tcp_branches(T, q0), q0)
    limits = JointLimits.a465(0.5)
    sim.start_trajectory(Trajectory.build(rest_to_rest(q0, q1, limits), q0, limits))
    while sim.moving:
        sim.step(5)
    q_end = sim.index.arm_q(sim.data)
    assert np.max(np.abs(q_end - q1)) > 3 * STALLED_RAD          # the table stopped it
    assert np.max(np.abs(sim.hold_q - q_end)) < 0.003             # held where it stood, not at q1
    sim.step(250)                                                 # 0.5 s on: it stays about there
    assert np.max(np.abs(sim.index.arm_q(sim.data) - q_end)) < 0.005
    assert np.max(np.abs(sim.hold_q - sim.index.arm_q(sim.data))) < 0.005
