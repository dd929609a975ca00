#!/usr/bin/env python3
"""The fault suite (issue 15): the main job once per injected fault, and a table of how each run ended.

    scripts/faults.sh                                   # every case, config/scenes/small.yaml
    scripts/faults.sh --cases kill_robot_node,estop --scene config/scenes/default.yaml --out /tmp/faults

Each case runs ``scripts/sort_cubes.sh --scene S --report OUT/<case>`` (in ``--domain``, default
216) and injects its fault once the run is under way (the first "placed in box" line):
    kill_<node>        kill -9 of camera_node, marker_detector_node, planner_node, coordinator_node,
                       robot_node (sort_cubes.sh restarts it; robot_node's restart brings the
                       simulated world back to the scene's start)
    robot_death_error  kill -9 of robot_node with the coordinator's recover_timeout_s 0: the run ends
                       in ERROR; the note gives the wall seconds from the kill to the coordinator's
                       ERROR line
    estop              /robot/estop, 3 s later /robot/reset
    nan_photo          the next two frames also get a vision/markers message of the frame's stamp
                       with a NaN pose (the planner refuses those photos)
    frozen_clock       SIGSTOP of robot_node (no /clock, no robot/status) for 6 s, then SIGCONT
    slow_clock         /clock nearly stops while robot/status goes on: robot_node's real_time_factor
                       0.001 for 10 s, then back to its value
    full_disk          the report directory is a 64 MiB tmpfs, filled to the last byte mid-run
    full_disk_start    the report directory is a 16 KiB tmpfs (full before the nodes start)
    fuzz               1000 malformed messages on every subscribed topic (scripts/fuzz_messages.py)
                       during the run, from its first state on; no node may die
It prints a table (case, how the run ended: verdict.json's ending / exit code / the coordinator's
final state, cubes sorted of total and lost by ground truth, a note) and writes OUT/faults.json and
OUT/faults.md. Ground truth is the run's final_state.json, judged as the benchmark judges it; a run
without one (robot_node dead at the end, a full disk) is judged from the last sim/world_state this
script saw (a judge may know the world), and the note says so.
The full_disk cases mount a tmpfs (root only). On demand, not part of scripts/test.sh.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
SCRIPT = ROOT / "scripts" / "sort_cubes.sh"
NODES = ("camera_node", "marker_detector_node", "planner_node", "coordinator_node", "robot_node")
CASES = tuple(f"kill_{n}" for n in NODES) + ("robot_death_error", "estop", "nan_photo", "frozen_clock",
                                              "slow_clock", "full_disk", "full_disk_start", "fuzz")
STARTED = "placed in box"     # the progress line after which a fault is injected
LOG_STAMP = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[coordinator_node\]: (.*)$")


def node_pids(exe: str, marker: str) -> list[int]:
    """Processes running executable ``exe`` with ``marker`` (the report's params dir) in their command line."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            words = [w.decode(errors="replace") for w in (entry / "cmdline").read_bytes().split(b"\0") if w]
        except OSError:
            continue
        if any(w.endswith("/" + exe) or w == exe for w in words) and any(marker in w for w in words):
            pids.append(int(entry.name))
    return pids


class Judge:
    """An rclpy node of this script: the last sim/world_state, the frames' stamps, the injections."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo

        from cube_sorter_interfaces.msg import MarkerArray, WorldState

        rclpy.init()
        self.node = rclpy.create_node("fault_suite")
        self.world = None
        self.world_wall_s = 0.0
        self.resume_after_wall_s = None  # the first sim/world_state after this wall time is kept
        self.world_at_resume = None
        self.nan_frames = 0          # frames still to answer with a NaN photo
        self.nan_sent: list[float] = []
        self.reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                  reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(WorldState, "sim/world_state", self._on_world, 10)
        self.node.create_subscription(CameraInfo, "camera/camera_info", self._on_info,
                                      QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE))
        self.node.create_subscription(CameraInfo, "camera/camera_info", self._on_info, qos_profile_sensor_data)
        self.markers_pub = self.node.create_publisher(MarkerArray, "vision/markers", self.reliable)
        self._last_info_stamp = None
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        import rclpy

        while rclpy.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def _on_world(self, msg) -> None:
        self.world, self.world_wall_s = msg, time.time()
        if self.resume_after_wall_s is not None and self.world_wall_s > self.resume_after_wall_s \
                and self.world_at_resume is None:
            self.world_at_resume = msg

    def _on_info(self, msg) -> None:
        from cube_sorter_interfaces.msg import Marker, MarkerArray

        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self.nan_frames <= 0 or key == self._last_info_stamp:
            return
        self._last_info_stamp = key
        self.nan_frames -= 1
        out = MarkerArray()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = "base_link"
        m = Marker(marker_id=10, kind=Marker.KIND_CUBE, layer=0, views=1)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float("nan"), 0.0, 0.02
        m.pose.orientation.w = 1.0
        out.markers = [m]
        self.markers_pub.publish(out)
        self.nan_sent.append(key[0] + 1e-9 * key[1])

    def call_trigger(self, service: str, timeout_s: float = 10.0) -> str:
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                return f"{service}: no server"
            fut = client.call_async(Trigger.Request())
            end = time.monotonic() + timeout_s
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.02)
            res = fut.result() if fut.done() else None
            return f"{service}: {'no answer' if res is None else res.message}"
        finally:
            self.node.destroy_client(client)

    def set_double(self, node: str, name: str, value: float, timeout_s: float = 10.0) -> str:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        client = self.node.create_client(SetParameters, f"/{node}/set_parameters")
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                return "no parameter service"
            req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)))])
            fut = client.call_async(req)
            end = time.monotonic() + timeout_s
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.02)
            res = fut.result() if fut.done() else None
            if res is None:
                return "no answer"
            r = res.results[0]
            return "set" if r.successful else f"refused: {r.reason}"
        finally:
            self.node.destroy_client(client)

    def world_doc(self, scene_name: str, ws=None) -> dict | None:
        """The last sim/world_state (or ``ws``) as a final_state.json document."""
        ws = self.world if ws is None else ws
        if ws is None:
            return None
        import math

        def pos(p):
            return [p.position.x, p.position.y, p.position.z]

        return {"scene": scene_name, "sim_time": ws.header.stamp.sec + 1e-9 * ws.header.stamp.nanosec,
                "cubes": [{"name": c.name, "marker_id": int(c.marker_id), "position": pos(c.pose),
                           "quaternion_wxyz": [c.pose.orientation.w, c.pose.orientation.x, c.pose.orientation.y,
                                               c.pose.orientation.z]} for c in ws.cubes],
                "boxes": [{"marker_id": int(b.marker_id), "position": pos(b.pose),
                           "yaw": 2.0 * math.atan2(b.pose.orientation.z, b.pose.orientation.w),
                           "inner_size": list(b.inner_size_m)} for b in ws.boxes]}

    def fuzz(self, per_topic: int, seed: int, stop: threading.Event, counts: dict) -> None:
        """``per_topic`` messages on each topic of fuzz_messages.TOPICS, round robin."""
        import importlib
        import random

        import fuzz_messages as fm

        rng = random.Random(seed)
        pubs = {}
        for topic, (type_path, gen, qos) in fm.TOPICS.items():
            mod, cls = type_path.rsplit(".", 1)
            pubs[topic] = (self.node.create_publisher(getattr(importlib.import_module(mod), cls), topic,
                                                      self.latched if qos == "latched" else self.reliable), gen)
            counts[topic] = 0
        for k in range(per_topic):
            for topic, (pub, gen) in pubs.items():
                if stop.is_set():
                    return
                now = self.node.get_clock().now().nanoseconds * 1e-9
                if self.world is not None:
                    now = self.world.header.stamp.sec + 1e-9 * self.world.header.stamp.nanosec
                pub.publish(gen(rng, k, now))
                counts[topic] += 1
            time.sleep(0.005)

    def close(self) -> None:
        import rclpy

        rclpy.try_shutdown()
        self._thread.join(timeout=2)


@dataclass
class Run:
    case: str
    report: Path
    lines: list = field(default_factory=list)      # (wall s, line) of sort_cubes.sh's output
    notes: list = field(default_factory=list)
    injected_s: float | None = None
    rc: int | None = None
    extra: dict = field(default_factory=dict)


def _wait_line(run: Run, text: str, timeout_s: float, proc) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        if any(text in line for _, line in run.lines):
            return True
        time.sleep(0.1)
    return False


def _coordinator_lines(report: Path) -> list[tuple[float, str, str]]:
    path = report / "log_coordinator.txt"
    out = []
    if path.exists():
        for line in path.read_text(errors="replace").splitlines():
            m = LOG_STAMP.match(line)
            if m:
                out.append((float(m.group(2)), m.group(1), m.group(3)))
    return out


def inject(case: str, run: Run, judge: Judge, proc, args) -> None:
    marker = f"{run.report}/params/"
    if case.startswith("kill_") or case == "robot_death_error":
        exe = case[5:] if case.startswith("kill_") else "robot_node"
        pids = node_pids(exe, marker)
        if len(pids) != 1:
            run.notes.append(f"{exe}: {len(pids)} processes found, nothing killed")
            return
        run.injected_s = time.time()
        if exe == "robot_node":   # the world it had, and the one the restarted simulator resumes
            run.extra["world_at_kill"] = judge.world_doc("")
            judge.resume_after_wall_s = time.time() + 1.0  # the dead one's last messages are in by then
            judge.world_at_resume = None
        os.kill(pids[0], signal.SIGKILL)
        run.notes.append(f"kill -9 {exe}")
    elif case == "estop":
        run.injected_s = time.time()
        run.notes.append(judge.call_trigger("/robot/estop"))
        time.sleep(3.0)
        run.notes.append(judge.call_trigger("/robot/reset"))
    elif case == "nan_photo":
        judge.nan_frames = 2
        run.injected_s = time.time()
    elif case == "frozen_clock":
        pids = node_pids("robot_node", marker)
        if len(pids) != 1:
            run.notes.append(f"robot_node: {len(pids)} processes found, not stopped")
            return
        run.injected_s = time.time()
        os.kill(pids[0], signal.SIGSTOP)
        time.sleep(6.0)
        os.kill(pids[0], signal.SIGCONT)
        run.notes.append("robot_node stopped 6 s")
    elif case == "slow_clock":
        run.injected_s = time.time()
        before = _param_value(run.report / "params" / "robot_node.yaml", "real_time_factor", 0.0)
        answer = judge.set_double("robot_node", "real_time_factor", 0.001)
        time.sleep(10.0)
        back = judge.set_double("robot_node", "real_time_factor", before)
        run.notes.append(f"real_time_factor 0.001 for 10 s ({answer}, back to {before:g}: {back})")
    elif case == "full_disk":
        run.injected_s = time.time()
        filler = run.report / "filler.bin"
        written = 0
        try:
            with open(filler, "wb") as fh:
                while True:
                    fh.write(b"\0" * 65536)
                    fh.flush()
                    written += 65536
        except OSError as exc:
            run.notes.append(f"disk filled ({written >> 20} MiB, {exc.strerror})")
    elif case == "fuzz":
        run.injected_s = time.time()
        counts: dict = {}
        stop = threading.Event()
        run.extra["fuzz_counts"] = counts
        t = threading.Thread(target=judge.fuzz, args=(args.fuzz_count, args.seed, stop, counts), daemon=True)
        t.start()
        while t.is_alive() and proc.poll() is None:
            t.join(timeout=0.5)
        stop.set()
        t.join(timeout=5)
        sent = sum(counts.values())
        run.notes.append(f"{sent} messages on {len(counts)} topics in {time.time() - run.injected_s:.0f} s"
                         + ("" if proc.poll() is None else " (the run ended first)"))


def _param_value(path: Path, name: str, default: float) -> float:
    m = re.search(rf"^\s*{name}:\s*([-0-9.eE+]+)", path.read_text(), re.M) if path.exists() else None
    return float(m.group(1)) if m else default


def run_case(case: str, args, judge: Judge) -> Run:
    report = args.out / case
    if report.exists() and not os.path.ismount(report):
        shutil.rmtree(report)
    report.mkdir(parents=True, exist_ok=True)
    run = Run(case, report)
    mounted = False
    if case in ("full_disk", "full_disk_start"):
        size = "64m" if case == "full_disk" else "16k"
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(report)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            run.notes.append(f"tmpfs not mounted: {done.stderr.strip()}")
            run.rc = -1
            return run
        mounted = True
    cmd = [str(SCRIPT), "--scene", str(args.scene), "--report", str(report), "--timeout", str(args.timeout)]
    if case == "robot_death_error":
        pdir = args.out / "params-no-recovery"
        pdir.mkdir(parents=True, exist_ok=True)
        text = (ROOT / "config/params/coordinator_node.yaml").read_text()
        (pdir / "coordinator_node.yaml").write_text(re.sub(r"recover_timeout_s: [0-9.]+", "recover_timeout_s: 0.0",
                                                           text))
        cmd += ["--params", str(pdir)]
    env = dict(os.environ, CUBE_SORTER_KEEP_DOMAIN="1", ROS_DOMAIN_ID=str(args.domain), PYTHONUNBUFFERED="1")
    judge.world = None
    t0 = time.time()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            errors="replace", start_new_session=True)

    def read() -> None:
        for line in proc.stdout:
            run.lines.append((time.time(), line.rstrip("\n")))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        if case != "full_disk_start":
            if _wait_line(run, "[INIT]" if case == "fuzz" else STARTED, args.timeout, proc):
                inject(case, run, judge, proc, args)
            else:
                run.notes.append(f"no '{STARTED}' line: nothing injected")
        proc.wait(timeout=args.timeout + 120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
        run.notes.append("sort_cubes.sh did not end: stopped")
    reader.join(timeout=5)
    run.rc = proc.returncode
    run.extra["wall_s"] = round(time.time() - t0, 1)
    judge_run(run, args, judge)
    if mounted:
        keep = args.out / f"{case}-files"
        shutil.rmtree(keep, ignore_errors=True)
        shutil.copytree(report, keep, ignore=shutil.ignore_patterns("filler.bin"), dirs_exist_ok=True)
        subprocess.run(["umount", str(report)], check=False)
        shutil.rmtree(report, ignore_errors=True)
        keep.rename(report)
    return run


def judge_run(run: Run, args, judge: Judge) -> None:
    from cube_sorter_robot.outcome import judge as judge_doc
    from cube_sorter_robot.scene import load_scene

    out = "\n".join(line for _, line in run.lines)
    (run.report.parent / f"{run.case}.out.txt").write_text(out + "\n")
    verdict = _json(run.report / "verdict.json")
    rr = _json(run.report / "run_report.json")
    run.extra["ending"] = verdict.get("ending") if verdict else None
    run.extra["coordinator"] = rr.get("final_state") if rr else None
    run.extra["verdict_line"] = next((line for _, line in run.lines if line.startswith("verdict:")), "")
    scene = load_scene(str(args.scene))
    doc = _json(run.report / "final_state.json")
    source = "final_state.json"
    if doc is None:
        doc = judge.world_doc(scene.name)
        source = "the last sim/world_state seen"
    if doc is not None:
        v = judge_doc(scene, doc)
        run.extra.update(sorted=v.sorted_count, total=len(v.cubes), reachable=v.reachable_count, lost=v.lost,
                         truth=source)
        if source != "final_state.json":
            run.notes.append(f"judged from {source} (no final_state.json)")
    if run.extra.get("world_at_kill"):
        at_kill = judge_doc(scene, run.extra.pop("world_at_kill"))
        note = f"at the kill {at_kill.sorted_count}/{len(at_kill.cubes)} sorted, {at_kill.lost} lost"
        if judge.world_at_resume is not None:
            resumed = judge_doc(scene, judge.world_doc("", judge.world_at_resume))
            run.extra["sorted_at_resume"] = resumed.sorted_count
            note += f"; the restarted simulator resumed with {resumed.sorted_count} sorted"
        run.notes.append(note)
    died = [line for _, line in run.lines if " died (" in line]
    run.extra["deaths"] = died
    tracebacks = [p.name for p in run.report.glob("log_*.txt") if "Traceback" in p.read_text(errors="replace")]
    if "Traceback" in out:
        tracebacks.append("sort_cubes.sh output")
    run.extra["tracebacks"] = tracebacks
    if tracebacks:
        run.notes.append("traceback in " + ", ".join(tracebacks))
    killed = run.case[5:] if run.case.startswith("kill_") else ("robot_node" if run.case == "robot_death_error" else "")
    unexpected = [d for d in died if not (killed and f"{killed} died" in d)]
    if unexpected:
        run.notes.append("died: " + "; ".join(d.split("sort_cubes.sh: ", 1)[-1].split(":")[0] for d in unexpected))
    if run.injected_s is not None:
        _note_reaction(run)
    if run.case == "full_disk_start" or (run.case == "full_disk"):
        last = [line for _, line in run.lines if line.strip()][-3:]
        run.notes.append("last lines: " + " | ".join(last))


def _note_reaction(run: Run) -> None:
    """How soon the coordinator noticed the fault (its log's wall stamps) and whether it came back."""
    lines = [(t, level, text) for t, level, text in _coordinator_lines(run.report) if t >= run.injected_s - 0.05]
    err = next(((t, text) for t, level, text in lines if text.startswith("[ERROR]")), None)
    if err is not None:
        what = {"kill_robot_node": "robot_node death", "robot_death_error": "robot_node death",
                "frozen_clock": "the silence", "estop": "the e-stop"}.get(run.case, "the fault")
        run.notes.append(f"{what} noticed after {err[0] - run.injected_s:.2f} s wall: {err[1][8:][:90]}")
        back = next((t for t, level, text in lines if t > err[0] and text.startswith("[INIT]")), None)
        if back is not None:
            run.notes.append(f"resumed (INIT) {back - run.injected_s:.1f} s after the fault")
    refused = [text for t, level, text in lines if "refused the photo" in text]
    if refused:
        run.notes.append(f"{len(refused)} photos refused and retaken")


def _json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def row(run: Run) -> dict:
    e = run.extra
    ending = f"{e.get('ending') or '-'} / {run.rc} / {e.get('coordinator') or '-'}"
    sorted_ = f"{e['sorted']}/{e['total']}" if "sorted" in e else "unknown"
    lost = str(e["lost"]) if "lost" in e else "unknown"
    return {"case": run.case, "ended": ending, "sorted": sorted_, "lost": lost, "wall_s": e.get("wall_s"),
            "note": "; ".join(run.notes), "detail": e}


def table(rows: list[dict]) -> str:
    out = ["| case | ended (verdict / exit / coordinator) | sorted | lost | wall s | note |",
           "|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['case']} | {r['ended']} | {r['sorted']} | {r['lost']} | {r['wall_s']} | "
                   f"{r['note'].replace('|', '/')} |")
    return "\n".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default=",".join(CASES), help="comma-separated, of: " + ", ".join(CASES))
    parser.add_argument("--scene", type=Path, default=ROOT / "config/scenes/small.yaml")
    parser.add_argument("--out", type=Path, default=None, help="default reports/faults-<time>")
    parser.add_argument("--domain", type=int, default=216, help="ROS_DOMAIN_ID of the runs")
    parser.add_argument("--timeout", type=int, default=400, help="sort_cubes.sh --timeout per run [s]")
    parser.add_argument("--fuzz-count", type=int, default=1000, help="fuzz messages per topic")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad:
        parser.error(f"unknown case {', '.join(bad)} (cases: {', '.join(CASES)})")
    if not args.scene.is_file():
        parser.error(f"--scene {args.scene} does not exist")
    args.scene = args.scene.resolve()
    if any(c.startswith("full_disk") for c in cases) and os.geteuid() != 0:
        parser.error("the full_disk cases mount a tmpfs: run as root, or leave them out with --cases")
    args.out = (args.out or ROOT / "reports" / time.strftime("faults-%Y%m%d-%H%M%S")).resolve()
    args.out.mkdir(parents=True, exist_ok=True)
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    judge = Judge()
    rows = []
    try:
        for case in cases:
            print(f"faults: {case} ...", flush=True)
            run = run_case(case, args, judge)
            rows.append(row(run))
            r = rows[-1]
            print(f"faults: {case}: {r['ended']}, sorted {r['sorted']}, lost {r['lost']}; {r['note']}", flush=True)
            (args.out / "faults.json").write_text(json.dumps(rows, indent=2) + "\n")
    finally:
        judge.close()
    text = table(rows)
    (args.out / "faults.md").write_text(text + "\n")
    print(text)
    print(f"faults: {args.out}/faults.json, faults.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
