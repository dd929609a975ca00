"""The simulated A465 in MuJoCo behind robot_node's RobotBackend interface (no rclpy).

``MujocoSim`` is the physics alone, single-threaded and deterministic: the world built from a
scene (mjcf.py), servo references sampled from the running trajectory at every physics step,
the gripper's position servo, and ground-truth read-outs (``snapshot``, ``final_state``).

``SimRunner`` runs a simulation on a thread of its own: it steps physics in steps of
``SUBSLICE_S``, paced at ``real_time_factor`` (0 = as fast as the machine allows), and after each
slice of ``publish_period_s`` of sim time, and at once when a motion starts or ends, hands a
``SimSnapshot`` to a callback (robot_node publishes /clock, /joint_states and /sim/world_state
from it). ``MujocoBackend`` is a ``SimRunner`` of a
``MujocoSim`` behind robot_node's RobotBackend interface; the digital twin (twin.py) runs its
``TwinSim`` (the same MujocoSim, its servos following the MARS emulator) in a plain
``SimRunner``. Cubes are held by contact and friction only: nothing here ever sets a cube's pose
while the simulation runs.

Checkpoints (``MujocoBackend(checkpoint_path=...)``): each time the arm has come to rest with the
gripper open (nothing held), the whole physical state (every qpos and qvel, the servo references,
sim time) is written to that file atomically; a MujocoBackend whose checkpoint file exists when it
is made starts from it instead of from the scene. So a robot_node that died and is started again
(sort_cubes.sh's supervision) finds the world where it was at the last rest, not the scene's start:
at most the cube of the pick under way is back where it stood before that pick, and no cube is ever
in two places. A checkpoint of another scene or world is refused with one line.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import mjcf
from .backend import BackendError, RobotBackend
from .files import write_text_atomic
from .scene import Scene, SceneError, load_scene
from .trajectory import Trajectory
from .transforms import quat_wxyz_from_matrix, quat_wxyz_of_yaw

#: a trajectory has ended when sim time passed its duration and every joint is this close to
#: its last point (or ``SETTLE_TIMEOUT_S`` more passed)
SETTLE_TOLERANCE_RAD = 5e-4
SETTLE_TIMEOUT_S = 0.5
#: a trajectory that ends by SETTLE_TIMEOUT_S with a joint this far from its last point stalled
#: on a contact [rad]: the servo then holds the arm where it stands. Pushing on toward the end (a
#: descent stopped 0.05 rad short on a cube, the servo's 20000 N m/rad behind it) made the arm creep
#: while the coordinator planned the rise from joint_states: "coord-15-lift refused: segment from
#: the arm's position to point 0: joint_2 would accelerate at 14.56 rad/s^2" (stress 9400, 9402)
STALLED_RAD = 0.01
#: fast mode slows to ``idle_real_time_factor`` once no trajectory runs and no gripper command
#: came for this long [s of sim time] (the gripper closes or opens and is seen still on
#: joint_states well within it). A trajectory's end alone does not keep the pace up: the wait for
#: the next command then passes in sim time as it would on the real cell (before, the 0.5 s after
#: each end ran at the fast pace, and a round trip to the coordinator cost several times its wall
#: time in simulated time).
IDLE_AFTER_S = 0.5
#: the simulation thread steps physics, looks for a motion's end and paces itself in steps of this
#: much sim time [s], not a whole publishing slice (40 ms at 25 Hz): at the idle pace a command
#: that came just after a slice had been stepped waited for the next one, and a motion's end was
#: seen only at the slice's end (default scene: 40 ms of sim time, median, from a motion's end to
#: the next command taking effect, about 96 times a run)
SUBSLICE_S = 0.004
#: the checkpoint file's format (``MujocoSim.checkpoint``)
CHECKPOINT_FORMAT = "cube_sorter.sim_checkpoint/1"
#: a checkpoint is taken only with the gripper this much wider than a cube (it holds nothing) [m]
CHECKPOINT_OPEN_MARGIN_M = 0.004


#: sim_ros.pose_from_matrix imports this name; it is the shared conversion (w >= 0)
_quat_wxyz = quat_wxyz_from_matrix


@dataclass(frozen=True)
class BodyPose:
    name: str
    marker_id: int
    position_m: np.ndarray
    quaternion_wxyz: np.ndarray


@dataclass(frozen=True)
class SimSnapshot:
    """Ground truth after a slice of physics; everything in base_link, SI units."""

    sim_time_s: float
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    gripper_opening_m: float
    T_base_flange: np.ndarray
    cubes: tuple[BodyPose, ...]
    boxes: tuple[BodyPose, ...]
    moving: bool
    finger_qpos: np.ndarray = field(default_factory=lambda: np.zeros(2))


class MujocoSim:
    """Physics of one scene. Not thread-safe: MujocoBackend serialises access."""

    def __init__(self, scene: Scene, sleep: bool = True):
        import mujoco

        self.scene = scene
        self.model, self.data = mjcf.load_world(scene)
        if sleep:
            mjcf.let_resting_bodies_sleep(self.model)
        self.index = mjcf.RobotIndex.from_model(self.model)
        self._mujoco = mujoco
        self.cube_bodies = []
        for cube in scene.cubes:
            body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, cube.name)
            if body < 0:
                raise BackendError(f"the world has no body for cube '{cube.name}'")
            self.cube_bodies.append((cube, body))
        self._trajectory: Trajectory | None = None
        self._t0 = 0.0
        self._hold_q = self.index.arm_q(self.data)
        self._gripper_target = self.index.gripper_opening(self.data)
        self.index.set_arm_command(self.data, self._hold_q)
        self.index.set_gripper_opening(self.data, self._gripper_target)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    # -- commands --------------------------------------------------------------------------
    def step_servo(self, q_ref_rad: np.ndarray, dq_ref_rad_s: np.ndarray, gripper_opening_m: float) -> None:
        """One physics step with servo references from outside (the twin: the emulated MARS
        unit's axes): the arm's position and rate references, the gripper's opening. No
        trajectory of this class may run meanwhile."""
        self._hold_q = q_ref_rad
        self.index.set_arm_command(self.data, q_ref_rad, dq_ref_rad_s)
        self.set_gripper(gripper_opening_m)
        self._mujoco.mj_step(self.model, self.data)

    def start_trajectory(self, trajectory: Trajectory) -> None:
        self._trajectory = trajectory
        self._t0 = self.time_s

    def play(self, segments, limits, watch: Callable[[object], None] | None = None) -> None:
        """Run motion segments (``motion.Segment``: moves and gripper commands) here, without ROS:
        each move built from where the arm is and stepped until it has ended, then 50 ms more; each
        gripper command held for its duration, at least 0.5 s. ``watch(segment)`` every 10 ms of a
        move (scripts/push_sim.py, the physics tests)."""
        for seg in segments:
            if seg.kind == "gripper":
                self.set_gripper(seg.opening_m)
                self.step(round(max(seg.duration_s, 0.5) / self.timestep_s))
                continue
            if not seg.points:
                continue
            self.start_trajectory(Trajectory.build(seg.points, self.index.arm_q(self.data), limits))
            while self.moving:
                self.step(round(0.01 / self.timestep_s))
                if watch is not None:
                    watch(seg)
            self.step(round(0.05 / self.timestep_s))

    def halt(self) -> None:
        """Hold where the arm is now, at zero velocity."""
        self._trajectory = None
        self._hold_q = self.index.arm_q(self.data)
        self.index.set_arm_command(self.data, self._hold_q)

    def set_gripper(self, opening_m: float) -> None:
        self._gripper_target = float(min(max(opening_m, 0.0), mjcf.GRIPPER_OPENING_MAX_M))
        self.index.set_gripper_opening(self.data, self._gripper_target)

    @property
    def gripper_target(self) -> float:
        return self._gripper_target

    @property
    def moving(self) -> bool:
        return self._trajectory is not None

    @property
    def hold_q(self) -> np.ndarray:
        """The servo reference while no trajectory runs [rad]."""
        return self._hold_q

    # -- physics ---------------------------------------------------------------------------
    def step(self, n_steps: int) -> None:
        for _ in range(n_steps):
            traj = self._trajectory
            if traj is not None:
                t = self.time_s - self._t0
                q_ref, dq_ref = traj.sample(t)
                self.index.set_arm_command(self.data, q_ref, dq_ref)
                if t >= traj.duration_s:
                    q = self.index.arm_q(self.data)
                    err = np.max(np.abs(q - traj.final_positions))
                    if err < SETTLE_TOLERANCE_RAD or t >= traj.duration_s + SETTLE_TIMEOUT_S:
                        # stalled short of its end (a contact): the servo holds where the arm stands
                        # instead of pushing on, and the arm stays where joint_states say it is
                        self._hold_q = q if err > STALLED_RAD else traj.final_positions
                        self.index.set_arm_command(self.data, self._hold_q)
                        self._trajectory = None
            self._mujoco.mj_step(self.model, self.data)

    # -- checkpoints -----------------------------------------------------------------------
    def checkpoint(self) -> dict:
        """The whole physical state, to resume from (``restore``); JSON-ready."""
        return {"format": CHECKPOINT_FORMAT, "scene": self.scene.name,
                "cubes": [cube.name for cube, _ in self.cube_bodies], "nq": int(self.model.nq),
                "nv": int(self.model.nv), "time": self.time_s,
                "qpos": [float(v) for v in self.data.qpos], "qvel": [float(v) for v in self.data.qvel],
                "hold_q": [float(v) for v in self._hold_q], "gripper_target": self._gripper_target}

    def restore(self, doc: dict, source: str = "the checkpoint") -> None:
        """Start from ``doc`` (a ``checkpoint()`` of this scene's world) instead of the scene's start.
        Raises BackendError naming what does not match; nothing is changed then."""
        def refuse(why: str):
            raise BackendError(f"{source}: {why}; delete it to start from the scene")

        if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
            refuse(f"not a simulation checkpoint (format {CHECKPOINT_FORMAT} expected)")
        names = [cube.name for cube, _ in self.cube_bodies]
        if doc.get("scene") != self.scene.name or doc.get("cubes") != names:
            refuse(f"it is of scene '{doc.get('scene')}' with other cubes, not of scene '{self.scene.name}'")
        try:
            qpos = np.array(doc["qpos"], dtype=float)
            qvel = np.array(doc["qvel"], dtype=float)
            hold = np.array(doc["hold_q"], dtype=float)
            gripper, t = float(doc["gripper_target"]), float(doc["time"])
        except (KeyError, TypeError, ValueError) as exc:
            refuse(f"a missing or malformed field ({exc})")
        if qpos.shape != (self.model.nq,) or qvel.shape != (self.model.nv,) or hold.shape != (6,):
            refuse(f"its state sizes (qpos {qpos.size}, qvel {qvel.size}) are not this world's "
                   f"({self.model.nq}, {self.model.nv})")
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)) and np.all(np.isfinite(hold))
                and math.isfinite(gripper) and math.isfinite(t) and t >= 0):
            refuse("it holds a value that is not finite")
        self._mujoco.mj_resetData(self.model, self.data)   # (every cube awake again)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        self.data.time = t
        self._trajectory = None
        self._hold_q = hold
        self.index.set_arm_command(self.data, hold)
        self.set_gripper(gripper)
        self._mujoco.mj_forward(self.model, self.data)

    def holds_nothing(self) -> bool:
        """The gripper is open wider than a cube, and commanded so."""
        wide = self.scene.cube_size_m + CHECKPOINT_OPEN_MARGIN_M
        return self._gripper_target >= wide and self.index.gripper_opening(self.data) >= wide

    # -- ground truth ----------------------------------------------------------------------
    def cube_poses(self) -> tuple[BodyPose, ...]:
        out = []
        for cube, body in self.cube_bodies:
            out.append(BodyPose(cube.name, cube.marker_id, self.data.xpos[body].copy(),
                                self.data.xquat[body].copy()))
        return tuple(out)

    def box_poses(self) -> tuple[BodyPose, ...]:
        out = []
        for box in self.scene.boxes:
            q = np.array(quat_wxyz_of_yaw(box.yaw_rad))
            out.append(BodyPose(f"box_{box.marker_id}", box.marker_id, np.array([box.x_m, box.y_m, 0.0]), q))
        return tuple(out)

    def snapshot(self) -> SimSnapshot:
        return SimSnapshot(
            sim_time_s=self.time_s, q_rad=self.index.arm_q(self.data), dq_rad_s=self.index.arm_dq(self.data),
            gripper_opening_m=self.index.gripper_opening(self.data),
            T_base_flange=self.index.flange_pose(self.data), cubes=self.cube_poses(),
            boxes=self.box_poses(), moving=self.moving,
            finger_qpos=self.data.qpos[self.index.finger_qpos].copy())

    def final_state(self, scene_name: str = "") -> dict:
        """The simulator's ground truth in the final_state.json format of spec.md."""
        return {
            "scene": scene_name or self.scene.name,
            "sim_time": self.time_s,
            "cubes": [{"name": c.name, "marker_id": int(c.marker_id),
                       "position": [float(v) for v in c.position_m],
                       "quaternion_wxyz": [float(v) for v in c.quaternion_wxyz]}
                      for c in self.cube_poses()],
            "boxes": [{"marker_id": int(b.marker_id), "position": [float(v) for v in b.position_m],
                       "yaw": float(box.yaw_rad), "inner_size": [float(v) for v in self.scene.box_inner_size_m]}
                      for b, box in zip(self.box_poses(), self.scene.boxes)],
        }


def write_json_atomic(doc: dict, path: str | os.PathLike) -> Path:
    """Write ``doc`` as JSON to ``path`` atomically; its directory must exist."""
    return write_text_atomic(path, json.dumps(doc, indent=2) + "\n", make_parents=False)


def _read_checkpoint(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BackendError(f"checkpoint {path}: cannot be read ({exc}); delete it to start from the scene") from None


def load_scene_file(path: str) -> Scene:
    """The scene of ``path``; a bad file raises BackendError with the loader's one-line reason."""
    try:
        return load_scene(path)
    except SceneError as exc:
        raise BackendError(str(exc)) from None


class SimRunner:
    """A simulation stepped on its own thread, paced at ``real_time_factor``.

    ``sim`` is a MujocoSim or anything with its stepping interface: ``scene``, ``model``,
    ``data``, ``time_s``, ``timestep_s``, ``step(n)``, ``snapshot()``, ``final_state(name)``
    (and optionally ``close()``).

    Pace: ``real_time_factor`` sim seconds per wall second (0 = as fast as possible); while no
    trajectory runs and no gripper command came for ``IDLE_AFTER_S`` of sim time,
    ``idle_real_time_factor`` instead: with
    ``idle_always`` False (the mujoco backend) only when ``real_time_factor`` is 0, with True
    (the twin) whatever it is.
    """

    def __init__(self, sim, real_time_factor: float = 1.0, publish_period_s: float = 0.02,
                 idle_real_time_factor: float = 1.0, idle_always: bool = False):
        if real_time_factor < 0 or not math.isfinite(real_time_factor):
            raise ValueError(f"real_time_factor must be >= 0 (0 = as fast as possible), got {real_time_factor}")
        self.sim = sim
        self.scene = sim.scene
        self._lock = threading.Lock()
        self._rtf = float(real_time_factor)
        # with real_time_factor 0 (as fast as possible), time still passes at this pace while
        # nothing moves: waiting for perception then costs simulated time as it would on the
        # real cell, instead of racing the clock ahead for nothing
        self._idle_rtf = max(0.0, float(idle_real_time_factor))
        self._idle_always = bool(idle_always)
        self._last_activity_s = 0.0
        self._steps_per_slice = max(1, round(publish_period_s / self.sim.timestep_s))
        self._slice_s = self._steps_per_slice * self.sim.timestep_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._viewer = None
        self._error: str | None = None
        self.wall_time_s = 0.0
        self.checkpoint_path: Path | None = None  # MujocoBackend: where checkpoints go
        self.checkpoints_written = 0
        self.checkpoint_problem: str | None = None
        self._checkpoint_due = True

    def set_real_time_factor(self, rtf: float) -> None:
        self._rtf = max(0.0, float(rtf))

    # -- thread ----------------------------------------------------------------------------
    def start(self, on_tick: Callable[[SimSnapshot], None] | None = None, viewer: bool = False) -> None:
        if viewer:
            self._open_viewer()
        self._thread = threading.Thread(target=self._run, args=(on_tick,), name="mujoco", daemon=True)
        self._thread.start()

    def _open_viewer(self) -> None:
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            self._error = "viewer asked for but no display (DISPLAY unset): running headless"
            return
        try:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.sim.model, self.sim.data)
        except Exception as exc:  # the viewer is optional; the simulation goes on without it
            self._error = f"the MuJoCo viewer did not open ({exc}); running headless"

    def _run(self, on_tick) -> None:
        wall0 = time.monotonic()
        sim0 = self.sim.time_s
        last_rtf = None
        # physics and pacing go in steps of SUBSLICE_S; a slice's state is handed out when the
        # slice is complete, and at once when a motion starts or ends
        sub = max(1, min(self._steps_per_slice, round(SUBSLICE_S / self.sim.timestep_s)))
        published_s, published_moving = -math.inf, None
        while not self._stop.is_set():
            with self._lock:
                self.sim.step(sub)
                now_s, moving = self.sim.time_s, self.sim.moving
                at_rest = not moving and now_s - self._last_activity_s > IDLE_AFTER_S
                due = moving != published_moving or now_s - published_s >= self._slice_s - 1e-9
                snap = self.sim.snapshot() if due else None
                checkpoint = None
                if due and self.checkpoint_path is not None:
                    if not at_rest:
                        self._checkpoint_due = True
                    elif self._checkpoint_due and self.sim.holds_nothing():
                        checkpoint, self._checkpoint_due = self.sim.checkpoint(), False
            if due:
                published_s, published_moving = now_s, moving
                if checkpoint is not None:
                    self._write_checkpoint(checkpoint)
                if self._viewer is not None and self._viewer.is_running():
                    self._viewer.sync()
                if on_tick is not None:
                    try:
                        on_tick(snap)
                    except Exception as exc:  # noqa: BLE001 - physics goes on; the status reports it
                        self._error = f"publishing the simulation state failed: {exc!r}"
            rtf = self._idle_rtf if at_rest and (self._rtf == 0 or self._idle_always) else self._rtf
            if rtf != last_rtf:  # a new pace counts from now
                wall0, sim0, last_rtf = time.monotonic(), now_s, rtf
            elif rtf > 0:
                ahead = (now_s - sim0) / rtf - (time.monotonic() - wall0)
                if ahead > 0:
                    self._stop.wait(ahead)
                elif ahead < -0.5:  # fell behind (a slow machine): do not try to catch up
                    wall0 = time.monotonic()
                    sim0 = now_s
            else:
                wall0 = time.monotonic()
                sim0 = now_s

    def _write_checkpoint(self, doc: dict) -> None:
        """A checkpoint that cannot be written is no fault of the arm: physics goes on, and
        ``checkpoint_problem`` says why (robot_node logs it once)."""
        try:
            write_json_atomic(doc, self.checkpoint_path)
            self.checkpoints_written += 1
        except OSError as exc:
            self.checkpoint_problem = f"cannot write the checkpoint {self.checkpoint_path}: {exc}"

    def take_error(self) -> str | None:
        err, self._error = self._error, None
        return err

    def snapshot(self) -> SimSnapshot:
        with self._lock:
            return self.sim.snapshot()

    def final_state(self, scene_name: str = "") -> dict:
        with self._lock:
            return self.sim.final_state(scene_name)

    def stop_soon(self) -> None:
        """Let the simulation thread end after this slice (called from its own callback)."""
        self._stop.set()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._viewer is not None:
            self._viewer.close()
        if hasattr(self.sim, "close"):
            self.sim.close()


class MujocoBackend(SimRunner, RobotBackend):
    """A MujocoSim stepped on its own thread (SimRunner), driven through RobotBackend."""

    name = "mujoco"
    gripper_max_opening_m = mjcf.GRIPPER_OPENING_MAX_M

    def __init__(self, scene: Scene, real_time_factor: float = 1.0, publish_period_s: float = 0.02,
                 idle_real_time_factor: float = 1.0, checkpoint_path: str | os.PathLike | None = None):
        super().__init__(MujocoSim(scene), real_time_factor=real_time_factor, publish_period_s=publish_period_s,
                         idle_real_time_factor=idle_real_time_factor)
        self.resumed_from: Path | None = None
        if checkpoint_path:
            self.checkpoint_path = Path(checkpoint_path)
            if self.checkpoint_path.exists():
                self.sim.restore(_read_checkpoint(self.checkpoint_path), f"checkpoint {self.checkpoint_path}")
                self.resumed_from = self.checkpoint_path
                self._last_activity_s = self.sim.time_s

    @classmethod
    def from_scene_file(cls, path: str, **kwargs) -> "MujocoBackend":
        return cls(load_scene_file(path), **kwargs)

    # -- RobotBackend ----------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        with self._lock:
            return self.sim.index.arm_q(self.sim.data)

    def joint_velocities(self) -> np.ndarray:
        with self._lock:
            return self.sim.index.arm_dq(self.sim.data)

    def commanded_positions(self) -> np.ndarray:
        with self._lock:
            return np.array(self.sim.hold_q, dtype=float)

    def execute(self, trajectory: Trajectory) -> None:
        with self._lock:
            self.sim.start_trajectory(trajectory)

    def is_moving(self) -> bool:
        with self._lock:
            return self.sim.moving

    def halt(self) -> None:
        with self._lock:
            self.sim.halt()

    def set_gripper(self, opening_m: float, max_force_n: float = 0.0) -> None:
        with self._lock:
            self.sim.set_gripper(opening_m)
            self._last_activity_s = self.sim.time_s

    def gripper_opening(self) -> float:
        with self._lock:
            return self.sim.index.gripper_opening(self.sim.data)

    def gripper_target(self) -> float:
        return self.sim.gripper_target
