"""The simulated cage camera: renders the MuJoCo world of a scene at a given ground-truth state.

No rclpy and no physics: the world is compiled from the same scene file the robot node
simulates (cube_sorter_robot.mjcf), every body is placed from a world state (arm joints,
gripper opening, cube poses), and MuJoCo's offscreen renderer draws the scene camera's view.
Needs ``MUJOCO_GL=egl`` (or another working GL) on a headless machine.
"""
from __future__ import annotations

import os
from typing import Iterable

import numpy as np

from .camera_info import CameraIntrinsics


class SimCamera:
    def __init__(self, scene, width: int | None = None, height: int | None = None):
        import mujoco

        from cube_sorter_robot import mjcf

        os.environ.setdefault("MUJOCO_GL", "egl")
        self.scene = scene
        self._mujoco = mujoco
        self.model, self.data = mjcf.load_world(scene)
        cam = scene.camera
        self.width = int(width or cam.width_px)
        self.height = int(height or cam.height_px)
        if (self.width, self.height) != (cam.width_px, cam.height_px):
            # same field of view, another resolution: the principal point and focal scale with it
            if abs(self.width / self.height - cam.width_px / cam.height_px) > 1e-6:
                raise ValueError(f"{self.width}x{self.height} does not keep the camera's aspect ratio "
                                 f"{cam.width_px}x{cam.height_px}")
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, self.width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, self.height)
        self.camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, mjcf.CAMERA_NAME)
        self.index = mjcf.RobotIndex.from_model(self.model)
        self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        self._cube_qpos = {}
        for cube in scene.cubes:
            body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, cube.name)
            joint = self.model.body_jntadr[body]
            self._cube_qpos[cube.name] = int(self.model.jnt_qposadr[joint])
        self._finger_scale = self._calibrate_fingers()
        mujoco.mj_forward(self.model, self.data)

    def _calibrate_fingers(self) -> tuple[float, float]:
        """Finger joint value per metre of opening (the fingers move symmetrically)."""
        d = self.data
        fq = self.index.finger_qpos
        saved = d.qpos[fq].copy()
        samples = []
        for x in (0.0, 0.01):
            d.qpos[fq] = x
            self._mujoco.mj_kinematics(self.model, d)
            self._mujoco.mj_tendon(self.model, d)
            samples.append(self.index.gripper_opening(d))
        d.qpos[fq] = saved
        slope = (samples[1] - samples[0]) / 0.01
        return samples[0], slope

    def intrinsics(self) -> CameraIntrinsics:
        K = self.scene.camera.camera_matrix().copy()
        sx, sy = self.width / self.scene.camera.width_px, self.height / self.scene.camera.height_px
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = (self.width - 1) / 2.0
        K[1, 2] = (self.height - 1) / 2.0
        return CameraIntrinsics(self.width, self.height, K, np.zeros(5), camera_name="sim_cage_camera")

    def T_base_camera(self) -> np.ndarray:
        """Ground truth pose of camera_optical_frame in base_link, shape (4, 4)."""
        return self.scene.camera.T_base_optical()

    def set_state(self, joint_positions_rad: Iterable[float] | None = None, gripper_opening_m: float | None = None,
                  cubes: Iterable[tuple[str, Iterable[float], Iterable[float]]] = ()) -> None:
        """Place the bodies: arm joints [rad], gripper opening [m], cubes (name, xyz, wxyz)."""
        d = self.data
        if joint_positions_rad is not None:
            d.qpos[self.index.arm_qpos] = np.asarray(list(joint_positions_rad), dtype=float)
        if gripper_opening_m is not None:
            offset, slope = self._finger_scale
            d.qpos[self.index.finger_qpos] = (float(gripper_opening_m) - offset) / slope
        for name, pos, quat in cubes:
            adr = self._cube_qpos.get(name)
            if adr is None:
                continue  # a cube of another scene: ignore it
            d.qpos[adr:adr + 3] = np.asarray(list(pos), dtype=float)
            d.qpos[adr + 3:adr + 7] = np.asarray(list(quat), dtype=float)
        self._mujoco.mj_kinematics(self.model, d)

    def render(self) -> np.ndarray:
        """The camera's view as BGR uint8, shape (height, width, 3)."""
        self._renderer.update_scene(self.data, camera=self.camera_id)
        rgb = self._renderer.render()
        return np.ascontiguousarray(rgb[:, :, ::-1])

    def close(self) -> None:
        self._renderer.close()
