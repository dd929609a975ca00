#!/usr/bin/env bash
# The main job: sort every cube of a scene into its box, in simulation.
#
#   scripts/sort_cubes.sh [--scene FILE | --random N [--seed S] [--layers L]] [--report DIR]
#                         [--params DIR] [--realtime] [--viewer] [--timeout SECONDS]
#                         [--restart-coordinator-after SECONDS]   (robustness check: stop the
#                          coordinator mid-run and start it again; the run must still finish)
#
# Starts every node with `ros2 run` (robot_node, camera_node, marker_detector_node, planner_node,
# coordinator_node), prints one line per state change and per cube, stops every node at the end
# or on Ctrl-C, prints a summary and writes the report directory (default reports/<scene>-<time>):
# final_state.json (the simulator's ground truth), run_report.json, before.png, after.png,
# timeline.png, verdict.json, detections.jsonl (per camera frame: detection time, detections and
# refusals), camera_truth.jsonl (per frame: the simulator's pose of every cube) and the nodes' logs.
# Exit 0 only when every reachable cube ends in its box by the simulator's ground truth.
#
# Parameters: each node gets `--ros-args --params-file DIR/<node>.yaml` (standard ROS 2 params
# files), DIR being --params (default config/params); a node whose file DIR lacks takes
# config/params/<node>.yaml, so a DIR may hold only the files it changes. On top come `-p` flags
# for what changes per run only: scene file, calibration, report files, use_sim_time, --realtime,
# --viewer. The files used are copied into the report directory's params/.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

SCENE="$ROOT/config/scenes/default.yaml"
RANDOM_N="" SEED=0 LAYERS=3 REPORT="" REALTIME=0 VIEWER=0 TIMEOUT=3000 RESTART_AFTER=""
DEFAULT_PARAMS="$ROOT/config/params" PARAMS=""
usage() { sed -n '2,21p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
need() { [ -n "${2:-}" ] || { echo "sort_cubes.sh: $1 needs a value" >&2; exit 2; }; }
while [ $# -gt 0 ]; do
    case "$1" in
        --scene) need "$1" "${2:-}"; SCENE=$2; shift 2 ;;
        --random) need "$1" "${2:-}"; RANDOM_N=$2; shift 2 ;;
        --seed) need "$1" "${2:-}"; SEED=$2; shift 2 ;;
        --layers) need "$1" "${2:-}"; LAYERS=$2; shift 2 ;;
        --report) need "$1" "${2:-}"; REPORT=$2; shift 2 ;;
        --params) need "$1" "${2:-}"; PARAMS=$2; shift 2 ;;
        --timeout) need "$1" "${2:-}"; TIMEOUT=$2; shift 2 ;;
        --restart-coordinator-after) need "$1" "${2:-}"; RESTART_AFTER=$2; shift 2 ;;
        --realtime) REALTIME=1; shift ;;
        --viewer) VIEWER=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "sort_cubes.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
done
NODES=(robot_node camera_node marker_detector_node planner_node coordinator_node)
if [ -n "$PARAMS" ]; then
    [ -d "$PARAMS" ] || { echo "sort_cubes.sh: --params '$PARAMS' is not a directory" >&2; exit 2; }
    PARAMS=$(cd "$PARAMS" && pwd)
    for f in "$PARAMS"/*.yaml; do   # a misnamed file would be ignored without a word: refuse it
        [ -e "$f" ] || continue
        case " ${NODES[*]} " in
            *" $(basename "$f" .yaml) "*) ;;
            *) echo "sort_cubes.sh: --params: $f names no node (files are <node>.yaml for ${NODES[*]})" >&2; exit 2 ;;
        esac
    done
fi

"$ROOT/scripts/setup.sh" >&2 || { echo "sort_cubes.sh: setup failed (see above)" >&2; exit 1; }
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
# a domain of our own unless the user chose one, so two runs on one machine do not mix
if [ -z "${CUBE_SORTER_KEEP_DOMAIN:-}" ]; then
    for id in $(seq 60 100); do
        exec {lockfd}>"/tmp/cube_sorter_domain_$id.lock"
        if flock -n "$lockfd"; then export ROS_DOMAIN_ID=$id; break; fi
        exec {lockfd}>&-
    done
fi

stamp=$(date +%Y%m%d-%H%M%S)
if [ -n "$RANDOM_N" ]; then
    name="random-${RANDOM_N}-s${SEED}-l${LAYERS}"
    REPORT=${REPORT:-"$ROOT/reports/$name-$stamp"}
    mkdir -p "$REPORT"
    SCENE="$REPORT/scene.yaml"
    python "$ROOT/scripts/make_scene.py" --random "$RANDOM_N" --seed "$SEED" --layers "$LAYERS" --out "$SCENE" >/dev/null \
        || { echo "sort_cubes.sh: could not make the random scene (see above)" >&2; exit 1; }
else
    [ -f "$SCENE" ] || { echo "sort_cubes.sh: scene file '$SCENE' does not exist" >&2; exit 2; }
    name=$(basename "$SCENE" .yaml)
    REPORT=${REPORT:-"$ROOT/reports/$name-$stamp"}
    mkdir -p "$REPORT"
fi
REPORT=$(cd "$REPORT" && pwd)
rm -f "$REPORT/detections.jsonl" "$REPORT/camera_truth.jsonl"   # append-only logs of this run
python "$ROOT/scripts/make_scene.py" --check "$SCENE" > "$REPORT/scene_summary.txt" \
    || { echo "sort_cubes.sh: the scene is not valid: $(tail -1 "$REPORT/scene_summary.txt")" >&2; exit 2; }
cp "$SCENE" "$REPORT/scene.yaml" 2>/dev/null || true

# calibration of the simulated camera for this scene (its ground truth; see scripts/write_sim_ground_truth.py)
python "$ROOT/scripts/write_sim_ground_truth.py" --scene "$SCENE" --out "$REPORT/calibration" --name sim >/dev/null
INFO="$REPORT/calibration/camera_info/sim.yaml"
HANDEYE="$REPORT/calibration/hand_eye/sim.yaml"

# the parameter files of this run, --params' where it has one, into the report (the nodes read them there)
mkdir -p "$REPORT/params"
from_dir=()
for node in "${NODES[@]}"; do
    f="$DEFAULT_PARAMS/$node.yaml"
    if [ -n "$PARAMS" ] && [ -f "$PARAMS/$node.yaml" ]; then f="$PARAMS/$node.yaml"; from_dir+=("$node.yaml"); fi
    cp "$f" "$REPORT/params/$node.yaml" || { echo "sort_cubes.sh: cannot copy the parameter file $f" >&2; exit 2; }
done
[ -n "$PARAMS" ] && echo "sort_cubes.sh: parameters from $PARAMS: ${from_dir[*]:-none}; the rest from $DEFAULT_PARAMS"
P="$REPORT/params"
robot_run=()   # the files' values unless this run's options say otherwise
[ $REALTIME = 1 ] && robot_run+=(-p real_time_factor:=1.0)
[ $VIEWER = 1 ] && robot_run+=(-p viewer:=true)
echo "sort_cubes.sh: scene $SCENE ($(sed -n 3p "$REPORT/scene_summary.txt" | sed 's/^ *//')), report $REPORT"

pids=()
stop_all() {
    local p
    # SIGTERM: background jobs of a non-interactive shell ignore SIGINT; rclpy ends cleanly on TERM
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
    for _ in $(seq 50); do
        local alive=0
        for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
        [ $alive = 0 ] && return
        sleep 0.1
    done
    for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
}
trap 'echo; echo "sort_cubes.sh: interrupted, stopping the nodes"; stop_all; exit 130' INT TERM

start() {  # start NAME PKG EXE ARGS...: a node with its log in the report directory
    local log="$REPORT/log_$1.txt"; shift
    ros2 run "$@" > "$log" 2>&1 &
    pids+=($!)
}
sim=(-p use_sim_time:=true)   # the robot node publishes /clock; every other node runs on it
start robot cube_sorter_robot robot_node --ros-args --params-file "$P/robot_node.yaml" \
    -p scene_file:="$SCENE" ${robot_run[@]+"${robot_run[@]}"}
start camera cube_sorter_vision camera_node --ros-args --params-file "$P/camera_node.yaml" \
    -p scene_file:="$SCENE" -p camera_info_file:="$INFO" -p truth_log:="$REPORT/camera_truth.jsonl" "${sim[@]}"
start detector cube_sorter_vision marker_detector_node --ros-args --params-file "$P/marker_detector_node.yaml" \
    -p scene_file:="$SCENE" -p hand_eye_file:="$HANDEYE" -p frame_log:="$REPORT/detections.jsonl" "${sim[@]}"
start planner cube_sorter_planner planner_node --ros-args --params-file "$P/planner_node.yaml" \
    -p scene_file:="$SCENE" "${sim[@]}"
coordinator_log="$REPORT/log_coordinator.txt"
start_coordinator() {
    ros2 run cube_sorter_planner coordinator_node --ros-args --params-file "$P/coordinator_node.yaml" \
        -p scene_file:="$SCENE" -p report_dir:="$REPORT" "${sim[@]}" >> "$coordinator_log" 2>&1 &
    coord=$!
    pids+=($coord)
}
start_coordinator

# progress: the coordinator's transitions and cubes, as they happen
t0=$(date +%s)
tail -n +1 -F --pid=$$ "$coordinator_log" 2>/dev/null | grep --line-buffered -E '\[(INIT|PHOTO|BOXES|LAYER|ORDER|SORT_CUBE|DONE|ERROR)\]|placed in box|skipped|closed on nothing' \
    | sed -u -E 's/^\[[A-Z]+\] \[[0-9.]+\] \[coordinator_node\]: //' &
tailer=$!
rc=0
while kill -0 "$coord" 2>/dev/null; do
    if [ -n "$RESTART_AFTER" ] && [ $(( $(date +%s) - t0 )) -ge "$RESTART_AFTER" ]; then
        echo "sort_cubes.sh: stopping the coordinator mid-run (--restart-coordinator-after), then starting it again"
        kill -TERM "$coord"; wait "$coord" 2>/dev/null || true
        kept=(); for p in "${pids[@]}"; do [ "$p" != "$coord" ] && kept+=("$p"); done; pids=("${kept[@]}")
        RESTART_AFTER=""
        start_coordinator
        continue
    fi
    if [ $(( $(date +%s) - t0 )) -gt "$TIMEOUT" ]; then
        echo "sort_cubes.sh: no end after $TIMEOUT s (--timeout): stopping" >&2
        rc=124
        break
    fi
    for i in "${!pids[@]}"; do
        p=${pids[$i]}
        if [ "$p" != "$coord" ] && ! kill -0 "$p" 2>/dev/null; then
            echo "sort_cubes.sh: a node died; its log:" >&2
            ls -t "$REPORT"/log_*.txt | head -5 >&2
            rc=1
            break 2
        fi
    done
    sleep 0.5
done
if [ $rc = 0 ]; then wait "$coord" || rc=$?; fi
sleep 0.3
pkill -P $$ -x tail 2>/dev/null || true   # the progress pipeline's tail (it ends with us anyway)
kill "$tailer" 2>/dev/null || true
stop_all
wall=$(( $(date +%s) - t0 ))

if [ ! -f "$REPORT/final_state.json" ]; then
    echo "sort_cubes.sh: no final_state.json (the run did not finish; logs in $REPORT)" >&2
    exit $(( rc == 0 ? 1 : rc ))
fi
set +e
python - "$SCENE" "$REPORT" "$wall" <<'PY'
import json, sys
from pathlib import Path
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.outcome import judge_files
from cube_sorter_robot.files import write_text_atomic
scene, report, wall = load_scene(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3])
verdict = judge_files(scene, report / "final_state.json")
write_text_atomic(report / "verdict.json", json.dumps(verdict.to_dict(), indent=2) + "\n")
run = json.loads((report / "run_report.json").read_text()) if (report / "run_report.json").exists() else {}
t = run.get("timings", {})
sim = json.loads((report / "final_state.json").read_text())["sim_time"]
print("---")
print(f"summary: {verdict.sorted_count}/{len(verdict.cubes)} cubes in their box by ground truth "
      f"({verdict.reachable_count} reachable, {verdict.lost} lost, {verdict.misplaced} misplaced)")
print(f"time: {sim:.1f} s simulated, {wall:.0f} s wall (x{sim / max(wall, 1e-9):.1f} real time); "
      f"{60 * verdict.sorted_count / max(sim, 1e-9):.1f} cubes per simulated minute")
ph = t.get("phases", {})
if ph:
    print("phases (sim s / wall s): " + ", ".join(f"{k} {v['sim_s']:.1f}/{v['wall_s']:.1f}" for k, v in ph.items()))
print(f"verdict: {'SUCCESS' if verdict.success else 'FAILURE'}: {verdict.message}")
print(f"report: {report}")
sys.exit(0 if verdict.success else 1)
PY
verdict_rc=$?
[ $rc = 0 ] && rc=$verdict_rc
exit $rc
