#!/usr/bin/env python3
"""Latency across processes: a published 1920x1200 image to its detections on /vision/markers.

    . scripts/env.sh && python scripts/bench_vision_latency.py
    . scripts/env.sh && python scripts/bench_vision_latency.py --frames 50 --scenes 5 \
        --encoding mono8 bgr8 --reliable --taskset 1 --json latency.json

Renders ``--scenes`` random scenes (``random_scene`` of ``--cubes`` cubes in stacks of up to
``--layers``; seeds ``--seed`` upwards) with the simulated cage camera at its full 1920x1200,
through ``bench_vision.render`` (arm turned out of view), and keeps the frames in memory. Then:

1. in this process, the node's callback path on the same frames with the same detector and
   parameters (``msg_to_image``, ``to_gray``, ``MarkerDetector.detect_frame``,
   ``detections_to_msg``), pinned to ``--taskset``'s CPU when given, for comparison;
2. starts ``ros2 run cube_sorter_vision marker_detector_node`` as a child process (under
   ``taskset -c CPU`` with ``--taskset``; scene config/scenes/default.yaml, hand-eye
   config/hand_eye/sim_default.yaml, ``reliable_images`` from ``--reliable``/``--best-effort``,
   no debug image, ``frame_log`` in a temporary folder), waits until it subscribes
   camera/image_raw and camera/camera_info and publishes vision/markers, and publishes
   config/camera_info/sim_default.yaml until the node logs that it has the camera;
3. publishes one frame at a time with a stamp of its own, waits for the MarkerArray carrying
   that stamp (the node copies the image's header stamp into its output) and records the time
   from just before ``publish()`` to the arrival of the answer in this process; a frame without
   an answer after ``--timeout`` seconds is reported and the next one is sent. One warm-up frame
   per encoding is not counted;
4. after the child has stopped, reads the node's own ``detect_frame`` times per stamp from its
   ``frame_log`` (JSON lines with ``stamp``, ``total_ms``, ``detect_ms``). A node without that
   parameter ignores it and writes nothing: then its own time is reported as not exposed and
   the in-process times stand in for it.

Topics (relative names, so the defaults resolve to):
    /camera/image_raw     sensor_msgs/Image        published: mono8 or bgr8, frame_id
                                                   camera_optical_frame; RELIABLE depth 2
                                                   (--reliable, default) or sensor-data QoS
    /camera/camera_info   sensor_msgs/CameraInfo   published before every frame, same QoS
    /vision/markers       cube_sorter_interfaces/MarkerArray   subscribed, RELIABLE depth 10

Prints, per encoding: frames, answered, latency median / p95 / max in ms, the time spent in
``publish()``, the node's own detection time and the in-process times; writes everything, per
frame too, to ``--json OUT``. The child is stopped with SIGINT (then SIGTERM, then SIGKILL) at
the end, on Ctrl-C, SIGTERM or an error. Exit status: 0 when every frame got its answer, 1
otherwise or on an error, 2 on bad arguments, 130 on Ctrl-C. DDS stays on loopback
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is forced for this process and the child); the domain
is the environment's ROS_DOMAIN_ID.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # before anything starts rclpy

import bench_vision  # noqa: E402  (the rendering helpers; needs the sys.path entry above)
from cube_sorter_vision.cli_types import (  # noqa: E402
    non_negative_int as _non_negative_int, positive_float as _positive_float, positive_int as _positive_int)

ENCODINGS = ("mono8", "bgr8")
FRAME_ID = "camera_optical_frame"
MS = 1000.0
READY_LINE = "camera: "          # marker_detector_node logs it when a camera_info is accepted
LOG_TAIL_LINES = 30


class BenchError(RuntimeError):
    """The benchmark cannot go on (the detector does not start, answer or died)."""


def config_path(*parts: str) -> Path:
    return Path(os.environ.get("CUBE_SORTER_CONFIG", ROOT / "config"), *parts)


# -- arguments -------------------------------------------------------------------------------


def _cpu(text: str) -> int:
    try:
        cpu = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected one CPU number, got {text!r}") from None
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise argparse.ArgumentTypeError(f"CPU {cpu} is not one of this process's CPUs {allowed}")
    return cpu


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=_positive_int, default=30,
                        help="frames timed per encoding, cycling over the scenes (30)")
    parser.add_argument("--scenes", type=_positive_int, default=3,
                        help="random scenes to render (3)")
    parser.add_argument("--cubes", type=_positive_int, default=30, help="cubes per scene (30)")
    parser.add_argument("--layers", type=_positive_int, default=12, help="tallest stack (12)")
    parser.add_argument("--seed", type=_non_negative_int, default=0,
                        help="seed of the first scene (0)")
    parser.add_argument("--encoding", nargs="+", choices=ENCODINGS, default=list(ENCODINGS),
                        help="image encodings to time, in this order (mono8 bgr8)")
    qos = parser.add_mutually_exclusive_group()
    qos.add_argument("--reliable", dest="reliable", action="store_true", default=True,
                     help="RELIABLE images and reliable_images:=true, as the main job (default)")
    qos.add_argument("--best-effort", dest="reliable", action="store_false",
                     help="sensor-data (best-effort) images, the detector's default QoS")
    parser.add_argument("--taskset", type=_cpu, metavar="CPU",
                        help="pin the detector process (and the in-process measurement) to CPU")
    parser.add_argument("--timeout", type=_positive_float, default=5.0,
                        help="seconds to wait for each frame's answer (5)")
    parser.add_argument("--startup-timeout", type=_positive_float, default=60.0,
                        help="seconds to wait for the detector to be ready (60)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the results here")
    return parser.parse_args(argv)


# -- frames ----------------------------------------------------------------------------------
def render_scenes(args) -> tuple[list[dict], float]:
    """[{"name", "mono8": gray (H, W), "bgr8": BGR (H, W, 3)}] per scene; median render s."""
    from cube_sorter_robot.scene import random_scene

    from cube_sorter_vision.sim_camera import SimCamera

    scenes, render_times_s = [], []
    for k in range(args.scenes):
        scene = random_scene(args.cubes, args.seed + k, args.layers)
        camera = SimCamera(scene)
        try:
            t0 = time.perf_counter()
            gray = bench_vision.render(scene, camera)   # places the bodies, then renders
            render_times_s.append(time.perf_counter() - t0)
            frames = {"name": scene.name, "scene": scene, "mono8": gray}
            if "bgr8" in args.encoding:
                frames["bgr8"] = camera.render()        # the same state, in colour
        finally:
            camera.close()
        scenes.append(frames)
    return scenes, float(np.median(render_times_s))


def check_detector_scene(scenes: list[dict], detector_scene) -> None:
    """The detector node reads one scene file: the rendered scenes must share its dictionary,
    sizes, box ids and camera, or its answers would not be the in-process ones."""
    keys = ("dictionary", "cube_size_m", "cube_marker_size_m", "box_marker_size_m", "camera")
    for frames in scenes:
        scene = frames["scene"]
        differ = [k for k in keys if getattr(scene, k) != getattr(detector_scene, k)]
        if not set(b.marker_id for b in scene.boxes) <= set(detector_scene.box_marker_ids):
            differ.append("box_marker_ids")
        if differ:
            raise BenchError(f"scene {scene.name} differs from the detector's scene file in "
                             f"{', '.join(differ)}")


def build_messages(scenes: list[dict], encodings) -> dict:
    """{encoding: [sensor_msgs/Image per scene]}, built once; only the stamp changes later."""
    from cube_sorter_vision.ros_image import image_to_msg

    messages = {}
    for encoding in encodings:
        messages[encoding] = []
        for frames in scenes:
            msg = image_to_msg(frames[encoding], encoding)
            msg.header.frame_id = FRAME_ID
            messages[encoding].append(msg)
    return messages


# -- in-process reference --------------------------------------------------------------------
@contextlib.contextmanager
def pinned(cpu: int | None):
    """Every thread of this process on ``cpu`` (None: unchanged) inside the block."""
    if cpu is None:
        yield
        return
    tids = [int(t) for t in os.listdir("/proc/self/task")]
    saved = {tid: os.sched_getaffinity(tid) for tid in tids}
    try:
        for tid in tids:
            os.sched_setaffinity(tid, {cpu})
        yield
    finally:
        for tid, cpus in saved.items():
            with contextlib.suppress(ProcessLookupError):
                os.sched_setaffinity(tid, cpus)


def measure_in_process(detector, messages: list, frames: int) -> dict:
    """The node's image callback path, timed here on ``frames`` frames (cycling)."""
    from cube_sorter_vision.marker_detector_node import detections_to_msg
    from cube_sorter_vision.ros_image import msg_to_image, to_gray

    def callback_path(msg):
        image = msg_to_image(msg)
        frame = detector.detect_frame(to_gray(image, msg.encoding))
        return frame, detections_to_msg(frame.detections, msg.header)

    callback_path(messages[0])  # warm-up: the first call allocates
    times = {"callback_s": [], "detect_frame_s": [], "detect_markers_s": [], "markers": []}
    for i in range(frames):
        t0 = time.perf_counter()
        frame, out = callback_path(messages[i % len(messages)])
        times["callback_s"].append(time.perf_counter() - t0)
        times["detect_frame_s"].append(frame.total_time_s)
        times["detect_markers_s"].append(frame.detect_time_s)
        times["markers"].append(len(out.markers))
    return times


# -- the detector process --------------------------------------------------------------------
class DetectorProcess:
    """marker_detector_node started with ``ros2 run`` in a session of its own; its output is
    collected by a thread; :meth:`stop` ends it with SIGINT, then SIGTERM, then SIGKILL."""

    def __init__(self, command: list[str], env: dict):
        self.command = command
        self.lines: list[str] = []
        self.ready = threading.Event()
        self.proc = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if READY_LINE in line and "marker_detector_node" in line:
                self.ready.set()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self) -> str:
        tail = self.lines[-LOG_TAIL_LINES:]
        return "\n".join("    " + line for line in tail) or "    (no output)"

    def check_alive(self) -> None:
        if not self.alive():
            raise BenchError(f"marker_detector_node exited with status {self.proc.returncode}; "
                             f"its output:\n{self.log_tail()}")

    def stop(self) -> int:
        """Stop the process group; return the detector's exit status."""
        for sig, wait_s in ((signal.SIGINT, 10.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if not self.alive():
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=wait_s)
        self.proc.wait()
        self._reader.join(timeout=5.0)
        return self.proc.returncode

    def leftovers(self) -> bool:
        """Whether any process of the child's session is still there."""
        try:
            os.killpg(self.proc.pid, 0)
        except ProcessLookupError:
            return False
        return True


def detector_command(args, frame_log: Path) -> list[str]:
    ros2 = shutil.which("ros2")
    if ros2 is None:
        raise BenchError("no 'ros2' on the PATH: source scripts/env.sh first")
    command = [ros2, "run", "cube_sorter_vision", "marker_detector_node", "--ros-args",
               "-p", f"cell_file:={config_path('cell.yaml')}",
               "-p", f"hand_eye_file:={config_path('hand_eye', 'sim_default.yaml')}",
               "-p", "publish_debug_image:=false",
               "-p", f"reliable_images:={'true' if args.reliable else 'false'}",
               "-p", f"frame_log:={frame_log}"]
    if args.taskset is not None:
        taskset = shutil.which("taskset")
        if taskset is None:
            raise BenchError("--taskset needs the taskset command (util-linux)")
        command = [taskset, "-c", str(args.taskset), *command]
    return command


# -- the probe: publisher of frames, subscriber of answers -----------------------------------
class Probe:
    """This process's ROS side: publishes frames and camera_info, collects MarkerArrays."""

    def __init__(self, reliable: bool, info_msg):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        from cube_sorter_interfaces.msg import MarkerArray

        self.node = rclpy.create_node("bench_vision_latency")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        image_qos = qos_profile_sensor_data
        if reliable:
            image_qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
        self.image_pub = self.node.create_publisher(Image, "camera/image_raw", image_qos)
        self.info_pub = self.node.create_publisher(CameraInfo, "camera/camera_info", image_qos)
        markers_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(MarkerArray, "vision/markers", self._on_markers,
                                      markers_qos)
        self.info_msg = info_msg
        self.answers: dict[tuple[int, int], tuple[float, int]] = {}
        self._last_stamp_ns = 0

    def _on_markers(self, msg) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self.answers.setdefault(key, (time.perf_counter(), len(msg.markers)))

    def spin_for(self, duration_s: float) -> None:
        deadline = time.perf_counter() + duration_s
        while (left := deadline - time.perf_counter()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def new_stamp(self):
        """The clock's now, made strictly increasing (so every frame's stamp is unique)."""
        now = self.node.get_clock().now()
        stamp_ns = max(now.nanoseconds, self._last_stamp_ns + 1)
        self._last_stamp_ns = stamp_ns
        stamp = now.to_msg()
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        return stamp

    def publish_info(self) -> None:
        self.info_msg.header.stamp = self.new_stamp()
        self.info_pub.publish(self.info_msg)

    def wait_ready(self, detector: DetectorProcess, timeout_s: float) -> dict:
        """Until the detector is matched on all three topics and has accepted camera_info."""
        t0 = time.perf_counter()
        deadline = t0 + timeout_s
        node = self.node
        while not (node.count_subscribers("camera/image_raw") >= 1
                   and node.count_subscribers("camera/camera_info") >= 1
                   and node.count_publishers("vision/markers") >= 1):
            detector.check_alive()
            if time.perf_counter() > deadline:
                raise BenchError(f"marker_detector_node did not subscribe camera/image_raw and "
                                 f"camera/camera_info within {timeout_s:.0f} s; its output:\n"
                                 f"{detector.log_tail()}")
            self.executor.spin_once(timeout_sec=0.05)
        subscribed_s = time.perf_counter() - t0
        while not detector.ready.is_set():
            detector.check_alive()
            if time.perf_counter() > deadline:
                raise BenchError(f"marker_detector_node did not accept camera_info within "
                                 f"{timeout_s:.0f} s; its output:\n{detector.log_tail()}")
            self.publish_info()
            self.spin_for(0.2)
        return {"subscribed_s": subscribed_s, "camera_info_s": time.perf_counter() - t0}

    def time_frame(self, msg, detector: DetectorProcess, timeout_s: float) -> dict:
        """Publish ``msg`` with a new stamp; wait for its MarkerArray (or ``timeout_s``)."""
        self.publish_info()
        stamp = self.new_stamp()
        msg.header.stamp = stamp
        key = (stamp.sec, stamp.nanosec)
        t0 = time.perf_counter()
        self.image_pub.publish(msg)
        publish_s = time.perf_counter() - t0
        deadline = t0 + timeout_s
        while key not in self.answers and time.perf_counter() < deadline:
            detector.check_alive()
            self.executor.spin_once(timeout_sec=min(0.05, max(deadline - time.perf_counter(), 0)))
        answer = self.answers.get(key)
        return {"stamp": f"{stamp.sec}.{stamp.nanosec:09d}", "key": key,
                "stamp_s": stamp.sec + 1e-9 * stamp.nanosec, "publish_s": publish_s,
                "latency_s": None if answer is None else answer[0] - t0,
                "markers": None if answer is None else answer[1]}

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()


def run_encoding(probe: Probe, detector: DetectorProcess, messages: list, scenes: list[dict],
                 encoding: str, args, in_process: dict) -> dict:
    """Time ``args.frames`` frames of one encoding across processes."""
    for attempt in range(3):  # warm-up, not counted; best effort may lose one
        warm = probe.time_frame(messages[0], detector, args.timeout)
        if warm["latency_s"] is not None:
            break
        print(f"  {encoding}: warm-up frame {attempt + 1} got no answer within {args.timeout} s")
    else:
        raise BenchError(f"marker_detector_node answered none of 3 {encoding} warm-up frames; "
                         f"its output:\n{detector.log_tail()}")
    per_frame = []
    for i in range(args.frames):
        k = i % len(messages)
        result = probe.time_frame(messages[k], detector, args.timeout)
        result.update(index=i, scene=scenes[k]["name"],
                      markers_in_process=in_process["markers"][i])
        if result["latency_s"] is None:
            print(f"  {encoding}: frame {i} (scene {scenes[k]['name']}, stamp {result['stamp']}): "
                  f"no MarkerArray with this stamp within {args.timeout} s")
        per_frame.append(result)
    probe.spin_for(min(args.timeout, 1.0))  # answers that came too late are counted as late
    for result in per_frame:
        if result["latency_s"] is None and result["key"] in probe.answers:
            result["late"] = True
        del result["key"]
    return summarise(encoding, per_frame, in_process)


# -- results ---------------------------------------------------------------------------------
def stats_ms(values_ms) -> dict:
    values = [v for v in values_ms if v is not None]
    if not values:
        return {"median": None, "p95": None, "max": None, "min": None, "mean": None}
    return {"median": float(np.median(values)), "p95": bench_vision.percentile(values, 95),
            "max": float(np.max(values)), "min": float(np.min(values)),
            "mean": float(np.mean(values))}


def summarise(encoding: str, per_frame: list[dict], in_process: dict) -> dict:
    for r in per_frame:
        latency_s = r.pop("latency_s")
        r["latency_ms"] = None if latency_s is None else latency_s * MS
        r["publish_ms"] = r.pop("publish_s") * MS
    answered = [r for r in per_frame if r["latency_ms"] is not None]
    return {
        "encoding": encoding,
        "frames": len(per_frame),
        "answered": len(answered),
        "missing": [r["index"] for r in per_frame if r["latency_ms"] is None],
        "late": [r["index"] for r in per_frame if r.get("late")],
        "marker_count_mismatches": [r["index"] for r in answered
                                    if r["markers"] != r["markers_in_process"]],
        "latency_ms": stats_ms(r["latency_ms"] for r in answered),
        "publish_call_ms": stats_ms(r["publish_ms"] for r in per_frame),
        "node_ms": None,
        "in_process_ms": {
            "callback_path": stats_ms(v * MS for v in in_process["callback_s"]),
            "detect_frame": stats_ms(v * MS for v in in_process["detect_frame_s"]),
            "detect_markers": stats_ms(v * MS for v in in_process["detect_markers_s"]),
        },
        "per_frame": per_frame,
    }


def read_frame_log(path: Path) -> dict[float, dict]:
    """{stamp [s]: record} of the node's frame log; {} when it wrote none."""
    records = {}
    if not path.is_file():
        return records
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line torn by a kill
        if isinstance(record, dict) and isinstance(record.get("stamp"), (int, float)):
            records[float(record["stamp"])] = record
    return records


def add_node_times(result: dict, records: dict[float, dict]) -> None:
    """The node's own detect_frame / detectMarkers times of each frame, found by its stamp."""
    stamps_s = np.array(sorted(records))
    for frame in result["per_frame"]:
        record = None
        if len(stamps_s):
            i = int(np.argmin(np.abs(stamps_s - frame["stamp_s"])))
            if abs(stamps_s[i] - frame["stamp_s"]) < 1e-6:
                record = records[float(stamps_s[i])]
        frame["node_detect_frame_ms"] = None if record is None else record.get("total_ms")
        frame["node_detect_markers_ms"] = None if record is None else record.get("detect_ms")
    found = [f for f in result["per_frame"] if f["node_detect_frame_ms"] is not None]
    if found:
        result["node_ms"] = {
            "frames": len(found),
            "detect_frame": stats_ms(f["node_detect_frame_ms"] for f in found),
            "detect_markers": stats_ms(f["node_detect_markers_ms"] for f in found),
        }


def _fmt(stats: dict | None, keys=("median", "p95")) -> str:
    if stats is None:
        return "not exposed"
    return " / ".join("-" if stats[k] is None else f"{stats[k]:.1f}" for k in keys)


def print_table(results: list[dict]) -> None:
    columns = ("latency ms", "publish() ms", "node detect_frame", "in-process callback",
               "in-process detect_frame")
    widths = (20, 12, 17, 19, 23)
    kinds = ("median / p95 / max", "median", "median / p95", "median / p95", "median / p95")
    print(f"  {'encoding':8} {'frames':>6} {'answered':>8}   "
          + "   ".join(f"{c:>{w}}" for c, w in zip(columns, widths)))
    print(f"  {'':8} {'':>6} {'':>8}   " + "   ".join(f"{k:>{w}}" for k, w in zip(kinds, widths)))
    for r in results:
        ip = r["in_process_ms"]
        node = None if r["node_ms"] is None else r["node_ms"]["detect_frame"]
        cells = (_fmt(r["latency_ms"], ("median", "p95", "max")),
                 _fmt(r["publish_call_ms"], ("median",)), _fmt(node),
                 _fmt(ip["callback_path"]), _fmt(ip["detect_frame"]))
        print(f"  {r['encoding']:8} {r['frames']:>6} {r['answered']:>8}   "
              + "   ".join(f"{c:>{w}}" for c, w in zip(cells, widths)))
    for r in results:
        notes = []
        if r["missing"]:
            notes.append(f"no answer for frames {r['missing']}"
                         + (f" (late: {r['late']})" if r["late"] else ""))
        if r["marker_count_mismatches"]:
            notes.append(f"marker count differs from in-process in frames "
                         f"{r['marker_count_mismatches']}")
        if r["node_ms"] is not None and r["node_ms"]["frames"] < r["answered"]:
            notes.append(f"the node's frame log has {r['node_ms']['frames']} of the "
                         f"{r['answered']} answered frames")
        if notes:
            print(f"  {r['encoding']}: " + "; ".join(notes))


# -- main ------------------------------------------------------------------------------------
def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main(argv=None) -> int:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, _raise_interrupt)  # SIGTERM: the same clean stop as Ctrl-C
    from cube_sorter_robot.scene import SceneError

    from cube_sorter_vision.camera_info import CameraInfoError
    from cube_sorter_vision.hand_eye import HandEyeError

    try:
        return run(args)
    except KeyboardInterrupt:
        print("bench_vision_latency: interrupted", file=sys.stderr)
        return 130
    except (BenchError, SceneError, CameraInfoError, HandEyeError) as exc:
        print(f"bench_vision_latency: error: {exc}", file=sys.stderr)
        return 1


def run(args) -> int:
    from cube_sorter_robot.scene import load_scene

    from cube_sorter_vision.camera_info import load_camera_info
    from cube_sorter_vision.detection import MarkerDetector
    from cube_sorter_vision.hand_eye import load_hand_eye

    scene_file = config_path("scenes", "default.yaml")
    info_file = config_path("camera_info", "sim_default.yaml")
    hand_eye_file = config_path("hand_eye", "sim_default.yaml")
    detector_scene = load_scene(scene_file)
    intrinsics = load_camera_info(info_file)

    scenes, render_s = render_scenes(args)
    check_detector_scene(scenes, detector_scene)
    height, width = scenes[0]["mono8"].shape
    if (width, height) != (intrinsics.width, intrinsics.height):
        raise BenchError(f"the frames are {width}x{height} but {info_file} says "
                         f"{intrinsics.width}x{intrinsics.height}")
    messages = build_messages(scenes, args.encoding)
    pin = "" if args.taskset is None else f" pinned to CPU {args.taskset}"
    print(f"bench_vision_latency: {args.frames} frames per encoding over {args.scenes} scenes "
          f"of {args.cubes} cubes (stacks up to {args.layers}, seeds {args.seed}.."
          f"{args.seed + args.scenes - 1}), {width}x{height}, render {render_s * MS:.0f} ms/frame; "
          f"{'RELIABLE' if args.reliable else 'best-effort'} images; detector process"
          f"{pin or ' not pinned'}; ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}")

    # the same detector as the node builds (max_layers: the node's default)
    detector = MarkerDetector.from_scene(detector_scene, load_hand_eye(hand_eye_file),
                                         intrinsics, max_layers=16)
    in_process = {}
    with pinned(args.taskset):
        for encoding in args.encoding:
            in_process[encoding] = measure_in_process(detector, messages[encoding], args.frames)

    with tempfile.TemporaryDirectory(prefix="bench_vision_latency_") as tmp:
        frame_log = Path(tmp) / "frames.jsonl"
        session = run_detector(args, detector_command(args, frame_log), messages, scenes,
                               intrinsics, in_process)
        records = read_frame_log(frame_log)
    for result in session["results"]:
        add_node_times(result, records)
    report(args, session, scenes, (width, height), render_s, pin)
    complete = all(r["answered"] == r["frames"] for r in session["results"])
    return 0 if complete and session["exit_status"] == 0 and not session["leftovers"] else 1


def run_detector(args, command: list[str], messages: dict, scenes: list[dict], intrinsics,
                 in_process: dict) -> dict:
    """Start the detector, time every encoding's frames, stop it (also on errors and Ctrl-C)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from cube_sorter_vision.ros_image import intrinsics_to_msg

    child = None
    probe = None
    session = {"command": command, "results": []}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        child = DetectorProcess(command, dict(os.environ))
        session["pid"] = child.proc.pid
        probe = Probe(args.reliable, intrinsics_to_msg(intrinsics))
        probe.info_msg.header.frame_id = FRAME_ID
        session["ready_s"] = probe.wait_ready(child, args.startup_timeout)
        print(f"  detector pid {child.proc.pid}: subscribed after "
              f"{session['ready_s']['subscribed_s']:.1f} s, camera_info accepted after "
              f"{session['ready_s']['camera_info_s']:.1f} s")
        for encoding in args.encoding:
            session["results"].append(run_encoding(probe, child, messages[encoding], scenes,
                                                   encoding, args, in_process[encoding]))
    finally:
        # a second Ctrl-C must not cut the stop short (it is bounded: 20 s at most)
        previous_sigint = signal.signal(signal.SIGINT, signal.SIG_IGN)
        previous_sigterm = signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            if probe is not None:
                probe.close()
            rclpy.try_shutdown()
            if child is not None:
                session["exit_status"] = child.stop()
                session["leftovers"] = child.leftovers()
                if session["leftovers"]:
                    print(f"bench_vision_latency: processes of session {child.proc.pid} are "
                          "still running", file=sys.stderr)
        finally:
            signal.signal(signal.SIGINT, previous_sigint)
            signal.signal(signal.SIGTERM, previous_sigterm)
    session["warnings"] = [line for line in child.lines if "[WARN]" in line or "[ERROR]" in line]
    return session


def report(args, session: dict, scenes: list[dict], size: tuple[int, int], render_s: float,
           pin: str) -> None:
    results = session["results"]
    print_table(results)
    exposed = any(r["node_ms"] is not None for r in results)
    print("  latency: publish() called -> MarkerArray with the frame's stamp received here")
    if exposed:
        print("  node detect_frame: the node's own MarkerDetector.detect_frame time, from its "
              "frame_log")
    else:
        print("  node detect_frame: not exposed by this marker_detector_node (no frame_log "
              "parameter, no field in MarkerArray, no per-frame log line)")
    print("  in-process: this script, the node's callback path (msg_to_image, to_gray, "
          "detect_frame, detections_to_msg) and detect_frame alone, on the same frames"
          f"{',' + pin if pin else ''}")
    for line in session["warnings"][:10]:
        print(f"  detector log: {line}")
    print(f"  marker_detector_node exited with status {session['exit_status']}"
          f"{', but left processes behind' if session['leftovers'] else ''}")
    if args.json is None:
        return
    document = {
        "command": [sys.executable, *sys.argv],
        "frames": args.frames, "scenes": [s["name"] for s in scenes],
        "image_size": list(size), "reliable": args.reliable, "taskset": args.taskset,
        "timeout_s": args.timeout, "render_ms_median": render_s * MS,
        "detector_command": session["command"], "detector_pid": session["pid"],
        "detector_ready_s": session["ready_s"],
        "detector_exit_status": session["exit_status"],
        "detector_warnings": session["warnings"],
        "detector_processing_time": ("results.*.node_ms, from the node's frame_log" if exposed
                                     else "not exposed by marker_detector_node; see "
                                          "results.*.in_process_ms"),
        "results": {r["encoding"]: r for r in results},
    }
    from cube_sorter_robot.files import write_text_atomic

    write_text_atomic(args.json, json.dumps(document, indent=2) + "\n")
    print(f"  wrote {args.json}")


if __name__ == "__main__":
    raise SystemExit(main())
