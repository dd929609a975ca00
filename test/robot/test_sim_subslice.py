"""The simulation thread (mujoco_backend.SimRunner) steps and paces itself in steps of SUBSLICE_S:
a slice's state is published every ``publish_period_s`` of sim time, and a motion's end is published
within one such step of the physics step where it ended, not at the end of the slice it fell in.
Real physics on the SimRunner thread, as fast as possible (sim time only: no wall-clock bound).
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cube_sorter_robot.mujoco_backend import SUBSLICE_S, MujocoBackend
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.trajectory import JointLimits, Trajectory, rest_to_rest

ROOT = Path(__file__).resolve().parents[2]
SLICE_S = 0.04


def test_a_motions_end_is_published_within_a_subslice_and_the_slices_keep_their_period():
    backend = MujocoBackend(load_scene(ROOT / "config" / "scenes" / "small.yaml"), real_time_factor=0.0,
                            idle_real_time_factor=0.0, publish_period_s=SLICE_S)
    sim, ends, ticks, lock = backend.sim, [], [], threading.Lock()
    step = sim.step

    def step_noting_the_end(n):   # one physics step at a time: the sim time a motion ended at
        for _ in range(n):
            was = sim.moving
            step(1)
            if was and not sim.moving:
                ends.append(sim.time_s)

    sim.step = step_noting_the_end

    def on_tick(snap):
        with lock:
            ticks.append((snap.sim_time_s, snap.moving))

    backend.start(on_tick)
    try:
        time.sleep(0.1)
        limits = JointLimits.a465(0.7)
        for dq in (0.3, -0.5, 0.23):   # three turns of joint 1, each ending somewhere in a slice
            q0 = backend.commanded_positions()
            backend.execute(Trajectory.build(rest_to_rest(q0, q0 + np.array([dq, 0, 0, 0, 0, 0]), limits), q0, limits))
            end = time.monotonic() + 30.0
            while backend.is_moving():
                assert time.monotonic() < end, "the turn did not end"
                time.sleep(0.002)
            time.sleep(0.05)
    finally:
        backend.close()
    with lock:
        ticks = list(ticks)
    assert len(ends) == 3
    published_ends = [b[0] for a, b in zip(ticks, ticks[1:]) if a[1] and not b[1]]
    assert len(published_ends) == 3
    for ended, published in zip(ends, published_ends):
        assert 0.0 <= published - ended <= SUBSLICE_S + 1e-9
    # between transitions the state goes out once a slice
    for (t0, m0), (t1, m1) in zip(ticks, ticks[1:]):
        if m0 == m1:
            assert t1 - t0 == pytest.approx(SLICE_S, abs=1e-9)
