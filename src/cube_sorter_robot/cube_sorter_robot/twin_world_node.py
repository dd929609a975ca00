"""twin_world_node: the digital twin's world, the MARS emulator driving the MuJoCo arm (twin.py).

    ros2 run cube_sorter_robot twin_world_node --ros-args -p scene_file:=config/scenes/small.yaml \
        -p tty_link:=/tmp/mars_tty
    ros2 run cube_sorter_robot robot_node --ros-args -p backend:=crs97 -p tty_dev:=/tmp/mars_tty \
        -p use_sim_time:=true

Owns an emulated MARS 8 control unit on a pseudo-terminal and the MuJoCo world of ``scene_file``,
on one clock (emulated time = sim time); the arm's and the gripper's servos follow the unit's
axes, the cubes move by contact and friction only. robot_node's crs97 backend drives the unit
through ctu_crs, as on the real cell, and publishes joint_states and robot/status from it.

Publishes:
    clock              rosgraph_msgs/Clock                    sim time (= the unit's emulated time)
    sim/world_state    cube_sorter_interfaces/WorldState      ground truth, as the mujoco backend's
Services:
    sim/write_final_state   cube_sorter_interfaces/WriteFinalState   final_state.json
Parameters: config/params/twin_world_node.yaml has each with its unit and meaning (scene_file,
    time_scale, idle_time_scale, publish_rate_hz, tty_link, viewer).
"""
from __future__ import annotations

import functools
import os

from rclpy.node import Node

from .backend import BackendError
from .files import default_scene_file
from .mujoco_backend import SimRunner, load_scene_file
from .node_main import CheckedParameters, declare_read_only, run_node
from .sim_ros import SimPublisher
from .twin import TwinSim


class TwinWorldNode(CheckedParameters, Node):
    """Every parameter is read-only: ``ros2 param set`` is refused in one line (CheckedParameters)."""

    def __init__(self, **kwargs):
        super().__init__("twin_world_node", **kwargs)
        self.tty_link = ""
        p = functools.partial(declare_read_only, self)
        scene_file = p("scene_file", default_scene_file(), "scene YAML (config/scenes/*.yaml)")
        time_scale = p("time_scale", 4.0, "sim (= emulated) seconds per wall second while the unit is busy",
                       (0.01, 100.0))
        idle_scale = p("idle_time_scale", 1.0, "sim seconds per wall second while nothing moves", (0.01, 100.0))
        rate = p("publish_rate_hz", 25.0, "clock and sim/world_state rate [Hz]", (1.0, 500.0))
        tty_link = p("tty_link", "", "path of a symbolic link to the emulator's pty ('' = none)")
        viewer = p("viewer", False, "open the MuJoCo viewer (needs a display)")

        self.sim = TwinSim(load_scene_file(scene_file))
        self.runner = SimRunner(self.sim, real_time_factor=time_scale, idle_real_time_factor=idle_scale,
                                publish_period_s=1.0 / rate, idle_always=True)
        if tty_link:
            self._link(tty_link, self.sim.tty_path)
            self.tty_link = tty_link
        self.sim_publisher = SimPublisher(self, self.runner)
        self.runner.start(self.sim_publisher.on_sim_tick, viewer=viewer)
        self.create_timer(1.0, self._report_errors)
        self.get_logger().info(f"twin_world_node: MARS emulator on {self.sim.tty_path}"
                               f"{f' (link {tty_link})' if tty_link else ''}, time scale {time_scale:g} "
                               f"(idle {idle_scale:g}); scene {scene_file}")

    @staticmethod
    def _link(link: str, target: str) -> None:
        """Point ``link`` at ``target``, atomically (a new link renamed over the old one)."""
        tmp = f"{link}.{os.getpid()}.tmp"
        try:
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(target, tmp)
            os.replace(tmp, link)
        except OSError as exc:
            raise BackendError(f"cannot make the link tty_link '{link}' to {target}: {exc}") from None

    def _report_errors(self) -> None:
        err = self.runner.take_error()
        if err:
            self.get_logger().error(err)
        rejected = self.sim.emulator.rejected_commands
        if rejected:
            for line, why in rejected[:]:
                self.get_logger().warning(f"the MARS emulator did not understand {line!r}: {why}")
            del rejected[:]

    def destroy_node(self):
        if hasattr(self, "runner"):
            self.runner.close()
        if self.tty_link and os.path.islink(self.tty_link) and os.readlink(self.tty_link) == self.sim.tty_path:
            os.unlink(self.tty_link)
        super().destroy_node()


def main(args=None) -> int:
    return run_node(TwinWorldNode, "twin_world_node", (ValueError, BackendError), args=args)


if __name__ == "__main__":
    raise SystemExit(main())
