"""preflight: is the cell ready to sort? Each part checked in turn; the first that is not stops it.

    ros2 run cube_sorter_planner preflight --cell config/cell.yaml [--tty /dev/ttyUSB0 | --no-robot]
        [--timeout 15]

scripts/sort_cubes.sh --real (and --twin) runs it after camera_node and marker_detector_node have
started and before robot_node, so before anything moves. In order:

1. the cell file loads (cube_sorter_robot.cell);
2. its camera_info and hand-eye files exist, load, and are not older than the cell file;
3. the MARS control unit answers on ``--tty`` (a STAMP handshake; nothing moves), unless
   ``--no-robot``;
4. camera_node sends frames on camera/image_raw (triggered every few seconds while it offers
   camera/trigger and nothing came);
5. marker_detector_node's vision/markers of a frame show a box marker, every box id of the cell
   file, and no cube id outside the cell's dictionary.

One line per part that is ready (``preflight: <part>: ok ...``); at the first that is not, one line
``preflight: NOT READY: <what is wrong and what to do>`` on stderr and exit 1. Exit 0: ready.
The checks without ROS are in preflight_checks.py.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

PROG = "preflight"
#: Wall seconds between the triggers of a camera that sends frames only when asked.
TRIGGER_EVERY_S = 3.0


class NotReady(Exception):
    """A part of the cell is not ready; the message says what to do."""


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--cell", required=True, help="the cell file (config/cell.yaml)")
    robot = ap.add_mutually_exclusive_group()
    robot.add_argument("--tty", default="/dev/ttyUSB0", help="the MARS unit's serial device (default %(default)s)")
    robot.add_argument("--no-robot", action="store_true", help="do not check the controller")
    ap.add_argument("--timeout", type=float, default=15.0, help="wall seconds to wait for a frame, for its "
                    "markers and for the controller's answer (default %(default)s)")
    return ap


def _ok(part: str, detail: str) -> None:
    print(f"{PROG}: {part}: ok ({detail})", flush=True)


def _first(problems: list[str]) -> None:
    if problems:
        raise NotReady(problems[0] + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))


def check_files(args):
    from cube_sorter_robot.cell import CellError, load_cell

    from .preflight_checks import calibration_problems

    try:
        cell = load_cell(args.cell)
    except (CellError, OSError) as exc:
        raise NotReady(f"the cell file cannot be used: {exc}") from None
    _ok("cell file", f"{args.cell}: {cell.dictionary}, box ids {list(cell.box_marker_ids)}")
    _first(calibration_problems(cell, args.cell))
    _ok("calibration", f"{cell.camera_info_file}, {cell.hand_eye_file}")
    return cell


def check_controller(args) -> None:
    from .preflight_checks import controller_problem

    if args.no_robot:
        return
    why = controller_problem(args.tty, min(args.timeout, 5.0))
    if why:
        raise NotReady(why)
    _ok("controller", f"the MARS unit answers on {args.tty}")


def check_camera_and_markers(args, cell) -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import Image
    from std_srvs.srv import Trigger

    from cube_sorter_interfaces.msg import Marker, MarkerArray
    from cube_sorter_robot.scene import aruco_dictionary_size

    from .preflight_checks import marker_problems

    rclpy.init(args=None)
    node = rclpy.create_node("preflight")
    frames, markers = [], []
    # a full frame is several MB: RELIABLE where camera_node publishes so (best effort loses
    # frames under load), and best effort for a camera_node that publishes best effort
    for qos in (QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE), qos_profile_sensor_data):
        node.create_subscription(Image, "camera/image_raw", frames.append, qos)
        node.create_subscription(MarkerArray, "vision/markers", markers.append, qos)
    trigger = node.create_client(Trigger, "camera/trigger")

    def wait_for(what: list, deadline: float, retrigger: bool = False) -> bool:
        """Spin until ``what`` holds something; ``retrigger``: call camera/trigger (when offered:
        a camera that sends frames only on demand) every TRIGGER_EVERY_S meanwhile."""
        next_trigger = time.monotonic()
        while time.monotonic() < deadline and not what:
            if retrigger and time.monotonic() >= next_trigger and trigger.service_is_ready():
                trigger.call_async(Trigger.Request())
                next_trigger = time.monotonic() + TRIGGER_EVERY_S
            rclpy.spin_once(node, timeout_sec=0.1)
        return bool(what)

    try:
        deadline = time.monotonic() + args.timeout
        if not wait_for(frames, deadline, retrigger=True):
            raise NotReady(f"camera_node sends no frames on camera/image_raw within {args.timeout:g} s: is the "
                           "camera connected and camera_node running (its log), the backend right?")
        frame = frames[-1]
        _ok("camera", f"{frame.width}x{frame.height} {frame.encoding} frames")
        markers.clear()
        if not wait_for(markers, time.monotonic() + args.timeout, retrigger=True):
            raise NotReady(f"marker_detector_node publishes nothing on vision/markers within {args.timeout:g} s "
                           "of a frame: is it running (its log)?")
        seen = markers[-1].markers
        boxes = [m.marker_id for m in seen if m.kind == Marker.KIND_BOX]
        cubes = [m.marker_id for m in seen if m.kind != Marker.KIND_BOX]
        _first(marker_problems(cell.box_marker_ids, boxes, cubes, aruco_dictionary_size(cell.dictionary)))
        _ok("markers", f"boxes {sorted(set(boxes))}, {len(cubes)} cube marker(s) seen")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    raw = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(remove_ros_args([PROG] + raw)[1:])
    if not args.timeout > 0:
        _parser().error(f"--timeout must be > 0 seconds, got {args.timeout}")
    try:
        cell = check_files(args)
        check_controller(args)
        check_camera_and_markers(args, cell)
    except NotReady as exc:
        print(f"{PROG}: NOT READY: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr, flush=True)
        return 130
    print(f"{PROG}: the cell is ready", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
