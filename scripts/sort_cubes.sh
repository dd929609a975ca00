#!/usr/bin/env bash
# The main job: sort every cube of a scene into its box, in simulation.
#
#   scripts/sort_cubes.sh [--scene FILE | --random N [--seed S] [--layers L]] [--report DIR]
#                         [--params DIR] [--realtime] [--viewer] [--timeout SECONDS] [--respawn N]
#                         [--restart-coordinator-after SECONDS]   (robustness check: stop the
#                          coordinator mid-run and start it again; the run must still finish)
#                         [--calibrate] [--twin]   (the digital twin of the real cell, below)
#   scripts/sort_cubes.sh --real [--cell FILE] [--tty DEV] [--camera basler|device] [--yes]
#                         [--report DIR] [--params DIR] [--timeout SECONDS] [--respawn N]
#
# Starts every node with `ros2 run` (robot_node, camera_node, marker_detector_node, planner_node,
# coordinator_node), prints one line per state change and per cube, stops every node at the end
# or on Ctrl-C, prints a summary and writes the report directory (default reports/<scene>-<time>):
# cell.yaml (the cell file the nodes but the simulator read: the scene's cell part, no cube or box
# position, with this run's calibration files), final_state.json (the simulator's ground truth),
# run_report.json, before.png, after.png,
# timeline.png, verdict.json, detections.jsonl (per camera frame: detection time, detections and
# refusals), camera_truth.jsonl (per frame: the simulator's pose of every cube) and the nodes' logs.
# An earlier run's files in DIR are first moved to DIR/previous-<time>/ (never judged).
#
# Calibration: by default the detector works with the simulated camera's true intrinsics and pose
# (scripts/write_sim_ground_truth.py). With --calibrate they are measured first, as on the real
# cell: `calibrate_camera --sim` (ChArUco board images rendered in this scene's camera), then, with
# robot_node and camera_node running, `calibrate_hand_eye --live --pick-free --put-back` (the arm
# picks a cube it sees, shows it to the camera in 15 poses, puts it back; its
# poses planned with config/hand_eye/sim_default.yaml as the rough guess); the other nodes then
# start with the files written (calibration/camera_info/calibrated.yaml,
# calibration/hand_eye/calibrated.yaml). calibration.json and verdict.json give each file's error
# against the truth; a calibration that fails ends the run (ending "calibration").
#
# Supervision, as ROS launch's respawn: a node that dies mid-run (any exit of robot_node,
# camera_node, marker_detector_node or planner_node; an exit of the coordinator other than its end,
# 0 after DONE or 2 after ERROR) is named on one line with its exit status, the last lines of its
# log follow, and it is started again with the same command line, at most --respawn N times per
# node (default 3; 0: never). robot_node is started again after the coordinator's robot_silence_s
# plus 1 s, and resumes the world from $REPORT/sim_checkpoint.json (the last rest with the gripper
# open); the coordinator recovers (ERROR, home, a fresh photo) and the run goes on.
#
# Endings, in verdict.json's "ending": done, error (the coordinator ended in ERROR), interrupted
# (Ctrl-C, SIGTERM), timeout (--timeout wall seconds since the nodes started), node_died (a node
# died with no restart left). At an early end the coordinator is stopped first (SIGTERM, 3 s: it
# writes run_report.json as INTERRUPTED), then robot_node writes the ground truth of that moment
# (sim/write_final_state), so the summary says what was sorted so far.
# --real: the real cell (README, "On the real cell"). No simulator and no ground truth: robot_node
# runs backend:=crs97 on --tty (default /dev/ttyUSB0), camera_node the --camera backend (default
# basler, or device), every node on the wall clock; the cell file (--cell, default
# config/cell.yaml) gives the calibration files. camera_node and marker_detector_node start first,
# then `ros2 run cube_sorter_planner preflight` checks the cell file, its calibration files, the
# controller (nothing moves), the camera's frames and the box markers; the first part not ready
# stops the run with one line (ending "preflight", exit 4). Then it asks before the first motion
# (robot_node homes the arm) unless --yes, and sorts. The summary is what the camera saw before and
# after, per box (scripts/seen_summary.py, seen_by_camera.json); --twin prints it too. Exit 0 when
# the coordinator is done and the last photo shows no cube outside the boxes.
#
# Exit 0 only when the run is done and every reachable cube is in its box by the simulator's
# ground truth; 1: done, but not all sorted (or no ground truth); 2: error, or a refused option;
# 3: node_died or calibration; 124: timeout; 130: interrupted.
#
# Parameters: each node gets `--ros-args --params-file DIR/<node>.yaml` (standard ROS 2 params
# files), DIR being --params (default config/params); a node whose file DIR lacks takes
# config/params/<node>.yaml, so a DIR may hold only the files it changes. On top come `-p` flags
# for what changes per run only: scene file (robot_node, camera_node), cell file (the others),
# calibration, report files, use_sim_time, --realtime,
# --viewer. The files used are copied into the report directory's params/.
#
# --twin: the digital twin of the real cell. robot_node runs with backend:=crs97 and drives the
# ctu_crs driver (serial protocol, homing, coordinated moves, gripper ADC) over a pseudo-terminal
# (DIR/mars_tty) into twin_world_node's emulated MARS 8 control unit, whose axis positions (IRC)
# and gripper set-point (ADC) drive the MuJoCo arm's and gripper's servos; the cubes move by
# physics only. twin_world_node publishes /clock (the unit's emulated time, config/params/
# twin_world_node.yaml: time_scale while the unit is busy, idle_time_scale while nothing moves),
# sim/world_state (the sim camera renders it) and writes final_state.json: the run is judged by
# ground truth as in simulation. --realtime sets its time_scale to 1; --viewer opens its viewer.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

SCENE="$ROOT/config/scenes/default.yaml"
RANDOM_N="" SEED=0 LAYERS=3 REPORT="" REALTIME=0 VIEWER=0 TIMEOUT=3000 RESTART_AFTER="" RESPAWN=3 CALIBRATE=0 TWIN=0
REAL=0 CELL_ARG="" TTY_DEV="" CAMERA="" YES=0 SCENE_GIVEN=0
DEFAULT_PARAMS="$ROOT/config/params" PARAMS=""
usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "${BASH_SOURCE[0]}"; }
refuse() { echo "sort_cubes.sh: $*" >&2; exit 2; }
need() { [ -n "${2:-}" ] || refuse "$1 needs a value"; }
# option values: checked here, before anything is set up or started
whole() {  # whole OPTION VALUE MIN: a whole number >= MIN
    [[ $2 =~ ^[0-9]{1,9}$ ]] && [ $((10#$2)) -ge "$3" ] || refuse "$1 takes a whole number >= $3, not '$2'"
}
positive() {  # positive OPTION VALUE: a number of seconds > 0 (decimals allowed)
    [[ $2 =~ ^[0-9]{1,9}([.][0-9]+)?$ ]] && [ "$(ms_of "$2")" -gt 0 ] \
        || refuse "$1 takes a positive number of seconds, not '$2'"
}
ms_of() {  # ms_of SECONDS: whole milliseconds of a checked decimal number
    local int=${1%%.*} frac=""
    [[ $1 == *.* ]] && frac=${1#*.}
    frac="${frac}000"
    echo $(( 10#$int * 1000 + 10#${frac:0:3} ))
}
while [ $# -gt 0 ]; do
    case "$1" in
        --scene) need "$1" "${2:-}"; SCENE=$2; SCENE_GIVEN=1; shift 2 ;;
        --random) need "$1" "${2:-}"; whole "$1" "$2" 0; RANDOM_N=$2; shift 2 ;;
        --seed) need "$1" "${2:-}"; whole "$1" "$2" 0; SEED=$2; shift 2 ;;
        --layers) need "$1" "${2:-}"; whole "$1" "$2" 1; LAYERS=$2; shift 2 ;;
        --report) need "$1" "${2:-}"; REPORT=$2; shift 2 ;;
        --params) need "$1" "${2:-}"; PARAMS=$2; shift 2 ;;
        --timeout) need "$1" "${2:-}"; positive "$1" "$2"; TIMEOUT=$2; shift 2 ;;
        --respawn) need "$1" "${2:-}"; whole "$1" "$2" 0; RESPAWN=$((10#$2)); shift 2 ;;
        --restart-coordinator-after) need "$1" "${2:-}"; positive "$1" "$2"; RESTART_AFTER=$2; shift 2 ;;
        --realtime) REALTIME=1; shift ;;
        --viewer) VIEWER=1; shift ;;
        --calibrate) CALIBRATE=1; shift ;;
        --twin) TWIN=1; shift ;;
        --real) REAL=1; shift ;;
        --cell) need "$1" "${2:-}"; CELL_ARG=$2; shift 2 ;;
        --tty) need "$1" "${2:-}"; TTY_DEV=$2; shift 2 ;;
        --camera) need "$1" "${2:-}"; case $2 in basler|device) CAMERA=$2 ;; *) refuse "--camera takes basler or device, not '$2'" ;; esac; shift 2 ;;
        --yes) YES=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "sort_cubes.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
done
if [ $REAL = 1 ]; then
    for o in "SCENE_GIVEN:--scene" "RANDOM_N:--random" "TWIN:--twin" "CALIBRATE:--calibrate" "REALTIME:--realtime" \
             "VIEWER:--viewer" "RESTART_AFTER:--restart-coordinator-after"; do
        var=${o%%:*} v=${!var}
        [ -z "$v" ] || [ "$v" = 0 ] || refuse "${o#*:} is for the simulated cell, not with --real"
    done
    CELL_ARG=${CELL_ARG:-$ROOT/config/cell.yaml} TTY_DEV=${TTY_DEV:-/dev/ttyUSB0} CAMERA=${CAMERA:-basler}
    [ -f "$CELL_ARG" ] || refuse "cell file '$CELL_ARG' does not exist (write one: README, 'The cell file')"
    CELL_ARG="$(cd "$(dirname "$CELL_ARG")" && pwd)/$(basename "$CELL_ARG")"
else
    for o in "CELL_ARG:--cell" "TTY_DEV:--tty" "CAMERA:--camera"; do
        var=${o%%:*}
        [ -z "${!var}" ] || refuse "${o#*:} is for the real cell: give --real too"
    done
    [ $YES = 0 ] || refuse "--yes is for the real cell: give --real too"
fi
TIMEOUT_MS=$(ms_of "$TIMEOUT")
RESTART_AFTER_MS=""
[ -n "$RESTART_AFTER" ] && RESTART_AFTER_MS=$(ms_of "$RESTART_AFTER")
NODES=(robot_node camera_node marker_detector_node planner_node coordinator_node twin_world_node)
if [ -n "$PARAMS" ]; then
    [ -d "$PARAMS" ] || refuse "--params '$PARAMS' is not a directory"
    PARAMS=$(cd "$PARAMS" && pwd)
    for f in "$PARAMS"/*.yaml; do   # a misnamed file would be ignored without a word: refuse it
        [ -e "$f" ] || continue
        case " ${NODES[*]} " in
            *" $(basename "$f" .yaml) "*) ;;
            *) refuse "--params: $f names no node (files are <node>.yaml for ${NODES[*]})" ;;
        esac
    done
fi
if [ -z "$RANDOM_N" ] && [ $REAL = 0 ]; then
    [ -f "$SCENE" ] || refuse "scene file '$SCENE' does not exist"
    SCENE="$(cd "$(dirname "$SCENE")" && pwd)/$(basename "$SCENE")"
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

# The report directory holds this run's files only: an earlier run's go to previous-<time>/ first.
# A scene or --params inside them is read from where they went.
set_aside_earlier_run() {
    local entries=() e base known=0 dest i=1
    shopt -s nullglob dotglob
    for e in "$REPORT"/*; do
        base=$(basename "$e")
        case $base in previous-*) continue ;; esac
        entries+=("$e")
        case $base in
            run_report.json|verdict.json|final_state.json|scene.yaml|cell.yaml|scene_summary.txt|log_*.txt|params|calibration|\
            calibration.json|mars_tty|\
            detections.jsonl|camera_truth.jsonl|before.png|after.png|timeline.png) known=1 ;;
        esac
    done
    shopt -u nullglob dotglob
    [ ${#entries[@]} -gt 0 ] || return 0
    [ $known = 1 ] || refuse "--report $REPORT holds files that are no run's report: give an empty or a new directory"
    dest="$REPORT/previous-$stamp"
    while [ -e "$dest" ]; do i=$((i + 1)); dest="$REPORT/previous-$stamp-$i"; done
    mkdir "$dest"
    mv -- "${entries[@]}" "$dest/"
    for e in SCENE PARAMS; do
        case ${!e} in "$REPORT"/previous-*) ;; "$REPORT"/*) printf -v "$e" '%s' "$dest/${!e#"$REPORT"/}" ;; esac
    done
    echo "sort_cubes.sh: $REPORT held an earlier run's files: moved to $dest/ (not judged)"
}

stamp=$(date +%Y%m%d-%H%M%S)
if [ $REAL = 1 ]; then
    name="real-$(basename "$CELL_ARG" .yaml)"
elif [ -n "$RANDOM_N" ]; then
    name="random-${RANDOM_N}-s${SEED}-l${LAYERS}"
else
    name=$(basename "$SCENE" .yaml)
fi
REPORT=${REPORT:-"$ROOT/reports/$name-$stamp"}
mkdir -p "$REPORT"
REPORT=$(cd "$REPORT" && pwd)
set_aside_earlier_run
if [ -n "$RANDOM_N" ]; then
    SCENE="$REPORT/scene.yaml"
    python "$ROOT/scripts/make_scene.py" --random "$RANDOM_N" --seed "$SEED" --layers "$LAYERS" --out "$SCENE" >/dev/null \
        || { echo "sort_cubes.sh: could not make the random scene (see above)" >&2; exit 1; }
fi
if [ $REAL = 0 ]; then
    # the simulated camera's calibration (this scene's ground truth; scripts/write_sim_ground_truth.py)
    # is written while the scene is checked
    python "$ROOT/scripts/write_sim_ground_truth.py" --scene "$SCENE" --out "$REPORT/calibration" --name sim \
        > "$REPORT/log_sim_ground_truth.txt" 2>&1 &
    truth_pid=$!
    python "$ROOT/scripts/make_scene.py" --check "$SCENE" > "$REPORT/scene_summary.txt" \
        || { wait "$truth_pid"; refuse "the scene is not valid: $(tail -1 "$REPORT/scene_summary.txt")"; }
    cp "$SCENE" "$REPORT/scene.yaml" 2>/dev/null || true
else
    python "$ROOT/scripts/make_cell.py" --check "$CELL_ARG" > "$REPORT/cell_check.txt" 2>&1 \
        || refuse "the cell file is not valid: $(tail -1 "$REPORT/cell_check.txt")"
fi

# from here on every ending writes verdict.json; before the nodes run, a signal ends it at once
PHASE=prepare STOP_REQUESTED=""
plain_verdict() {  # plain_verdict ENDING WHY: verdict.json of a run that has no ground truth to judge
    printf '{\n  "success": false,\n  "ending": "%s",\n  "why": "%s",\n  "ground_truth": false\n}\n' \
        "$1" "$2" > "$REPORT/verdict.json"
}
on_signal() {  # on_signal NAME
    case $PHASE in
        prepare)
            echo; echo "sort_cubes.sh: interrupted ($1) before the nodes started" >&2
            plain_verdict interrupted "$1 before the nodes started"
            exit 130 ;;
        run)
            [ -n "$STOP_REQUESTED" ] || { echo; echo "sort_cubes.sh: interrupted ($1): stopping the run" >&2; }
            STOP_REQUESTED=$1 ;;
        *) echo "sort_cubes.sh: $1 while stopping: still stopping (a few seconds)" >&2 ;;
    esac
}
trap 'on_signal SIGINT' INT
trap 'on_signal SIGTERM' TERM

if [ $REAL = 1 ]; then   # the lab's cell file and the calibration files it names
    CELL=$CELL_ARG
    INFO=$(python -c 'import sys; from cube_sorter_robot.cell import load_cell; print(load_cell(sys.argv[1]).camera_info_file)' \
        "$CELL") || refuse "cannot read the cell file $CELL"
else
wait "$truth_pid" || refuse "could not write the simulated camera's calibration: $(tail -1 "$REPORT/log_sim_ground_truth.txt")"
INFO="$REPORT/calibration/camera_info/sim.yaml"
HANDEYE="$REPORT/calibration/hand_eye/sim.yaml"
if [ $CALIBRATE = 1 ]; then
    echo "sort_cubes.sh: --calibrate: the camera's intrinsics from rendered ChArUco views (calibrate_camera --sim)"
    INFO="$REPORT/calibration/camera_info/calibrated.yaml"
    if ! ros2 run cube_sorter_vision calibrate_camera --sim --scene "$SCENE" --out "$INFO" \
            > "$REPORT/log_calibrate_camera.txt" 2>&1; then
        echo "sort_cubes.sh: calibrate_camera failed: $(tail -1 "$REPORT/log_calibrate_camera.txt")" >&2
        plain_verdict calibration "calibrate_camera failed (see log_calibrate_camera.txt)"
        exit 3
    fi
    grep -E "^(RMS reprojection|against the true)" "$REPORT/log_calibrate_camera.txt" | sed 's/^/    /'
fi
# the cell file of this run: all that the nodes but the simulator (robot_node, camera_node) know of the cell
CELL="$REPORT/cell.yaml"
python "$ROOT/scripts/make_cell.py" --scene "$SCENE" --camera-info "$INFO" --hand-eye "$HANDEYE" --out "$CELL" --present-boxes-only >/dev/null \
    || refuse "could not write the run's cell file $CELL (see above)"
fi
# a cell file made for the run is as old as its calibration (the pre-flight refuses calibration files
# older than the cell file: on the real cell, a cell file changed after the calibration)
[ $REAL = 1 ] || touch -r "$INFO" "$CELL"

# the parameter files of this run, --params' where it has one, into the report (the nodes read them there)
mkdir -p "$REPORT/params"
from_dir=()
for node in "${NODES[@]}"; do
    f="$DEFAULT_PARAMS/$node.yaml"
    if [ -n "$PARAMS" ] && [ -f "$PARAMS/$node.yaml" ]; then f="$PARAMS/$node.yaml"; from_dir+=("$node.yaml"); fi
    cp "$f" "$REPORT/params/$node.yaml" || refuse "cannot copy the parameter file $f"
done
[ -n "$PARAMS" ] && echo "sort_cubes.sh: parameters from $PARAMS: ${from_dir[*]:-none}; the rest from $DEFAULT_PARAMS"
P="$REPORT/params"
robot_run=()   # the files' values unless this run's options say otherwise
world_run=()   # --twin: twin_world_node's, likewise
if [ $TWIN = 1 ]; then
    [ $REALTIME = 1 ] && world_run+=(-p time_scale:=1.0)
    [ $VIEWER = 1 ] && world_run+=(-p viewer:=true)
else
    [ $REALTIME = 1 ] && robot_run+=(-p real_time_factor:=1.0)
    [ $VIEWER = 1 ] && robot_run+=(-p viewer:=true)
fi
if [ $REAL = 1 ]; then
    echo "sort_cubes.sh: the real cell of $CELL (controller $TTY_DEV, camera $CAMERA), report $REPORT"
    [ -e "$REPORT/cell.yaml" ] || ln -s "$CELL" "$REPORT/cell.yaml"
else
    echo "sort_cubes.sh: scene $SCENE ($(sed -n 3p "$REPORT/scene_summary.txt" | sed 's/^ *//')), report $REPORT"
fi

# --- the nodes: each under a short name, with its command line (for a restart) and its log ---
NAMES=()
declare -A PID=() EXE=() LOG=() RESTARTS=()
start() {  # start NAME PKG EXE ARGS...: remember the node's command line, then launch it
    local name=$1; shift
    NAMES+=("$name")
    EXE[$name]=$2 LOG[$name]="$REPORT/log_$name.txt" RESTARTS[$name]=0
    declare -ga "cmd_$name"
    local -n cmd="cmd_$name"
    cmd=("$@")
    launch "$name"
}
# Each node in a session of its own, so that Ctrl-C reaches this script only and the nodes stop in
# order (the coordinator first, robot_node after the ground truth); SIGTERM to each when we die.
ALONE=()
if setpriv --help 2>&1 | grep -q -- --pdeathsig; then ALONE=(setsid -w setpriv --pdeathsig TERM); fi
launch() {  # launch NAME: `ros2 run` its command line (setsid, setpriv and ros2 run exec: the pid is the node's)
    local -n cmd="cmd_$1"
    ${ALONE[@]+"${ALONE[@]}"} ros2 run "${cmd[@]}" >> "${LOG[$1]}" 2>&1 &
    PID[$1]=$!
}
alive() { kill -0 "${PID[$1]}" 2>/dev/null; }
stop_nodes() {  # stop_nodes GRACE_S NAME...: SIGTERM (rclpy ends cleanly on it), SIGKILL after GRACE_S
    local grace=$1 n any; shift
    for n in "$@"; do if alive "$n"; then kill -TERM "${PID[$n]}" 2>/dev/null || true; fi; done
    for _ in $(seq $((grace * 10))); do
        any=0
        for n in "$@"; do if alive "$n"; then any=1; fi; done
        [ $any = 1 ] || return 0
        sleep 0.1
    done
    for n in "$@"; do
        if alive "$n"; then
            echo "sort_cubes.sh: ${EXE[$n]} did not stop within $grace s of SIGTERM: killed" >&2
            kill -KILL "${PID[$n]}" 2>/dev/null || true
            wait "${PID[$n]}" 2>/dev/null || true
        fi
    done
}
exit_text() {  # exit_text STATUS: "exit status 1", "exit status 137, SIGKILL"
    if [ "$1" -gt 128 ] && [ "$1" -lt 160 ]; then echo "exit status $1, SIG$(kill -l $(($1 - 128)))"; else echo "exit status $1"; fi
}
tell_death() {  # tell_death NAME STATUS WHAT: one line naming it, then the last lines of its log
    echo "sort_cubes.sh: ${EXE[$1]} died ($(exit_text "$2")): $3; the last lines of ${LOG[$1]}:" >&2
    tail -n 6 "${LOG[$1]}" | sed 's/^/    | /' >&2
}
coordinator_state() {  # the coordinator's final_state in this run's run_report.json ("" when none)
    python -c 'import json, sys; print(json.load(open(sys.argv[1])).get("final_state", ""))' \
        "$REPORT/run_report.json" 2>/dev/null || true
}

# From the first node on nothing may end this script before it has stopped them all and written
# the verdict: no errexit (a Ctrl-C also kills the command it waits for, `sleep` say).
set +e
PHASE=run
sim=(-p use_sim_time:=true)   # the robot node (--twin: twin_world_node) publishes /clock; the others run on it
SIMULATOR=robot   # the node that serves sim/write_final_state
if [ $REAL = 1 ]; then
    sim=() SIMULATOR=""   # the wall clock, nothing simulated
    start camera cube_sorter_vision camera_node --ros-args --params-file "$P/camera_node.yaml" \
        -p backend:="$CAMERA" -p camera_info_file:="$INFO"
elif [ $TWIN = 1 ]; then
    SIMULATOR=twin TTY="$REPORT/mars_tty"
    rm -f "$TTY"
    start twin cube_sorter_robot twin_world_node --ros-args --params-file "$P/twin_world_node.yaml" \
        -p scene_file:="$SCENE" -p tty_link:="$TTY" ${world_run[@]+"${world_run[@]}"}
    for _ in $(seq 600); do   # the emulator's pty, before the driver opens it (60 s at most)
        [ -e "$TTY" ] || ! alive twin || [ -n "$STOP_REQUESTED" ] && break
        sleep 0.1
    done
    [ -e "$TTY" ] && echo "sort_cubes.sh: twin: MARS emulator on $(readlink "$TTY") ($TTY)" \
        || echo "sort_cubes.sh: twin_world_node gave no pty ($TTY): see ${LOG[twin]}" >&2
    TTY_DEV=$TTY YES=1   # robot_node starts after the pre-flight, as on the real cell (below)
else
    start robot cube_sorter_robot robot_node --ros-args --params-file "$P/robot_node.yaml" \
        -p scene_file:="$SCENE" -p checkpoint_file:="$REPORT/sim_checkpoint.json" ${robot_run[@]+"${robot_run[@]}"}
fi
if [ $REAL = 0 ]; then
    start camera cube_sorter_vision camera_node --ros-args --params-file "$P/camera_node.yaml" \
        -p scene_file:="$SCENE" -p camera_info_file:="$INFO" -p truth_log:="$REPORT/camera_truth.jsonl" "${sim[@]}"
fi
if [ $CALIBRATE = 1 ]; then
    echo "sort_cubes.sh: --calibrate: the camera's pose (calibrate_hand_eye --live --pick-free: the arm shows a cube to the camera)"
    HANDEYE="$REPORT/calibration/hand_eye/calibrated.yaml"
    ( ros2 run cube_sorter_vision calibrate_hand_eye --live --pick-free --put-back --no-prompt --poses 15 \
        --scene "$SCENE" --camera-info "$INFO" --out "$HANDEYE" --connect-timeout 60 \
        > "$REPORT/log_calibrate_hand_eye.txt" 2>&1 ) &
    calib_pid=$!
    while kill -0 "$calib_pid" 2>/dev/null && [ -z "$STOP_REQUESTED" ]; do sleep 0.5; done
    calib_rc=0
    if [ -n "$STOP_REQUESTED" ]; then kill -TERM "$calib_pid" 2>/dev/null; fi
    wait "$calib_pid" 2>/dev/null || calib_rc=$?
    if [ -n "$STOP_REQUESTED" ] || [ $calib_rc != 0 ] || [ ! -f "$HANDEYE" ]; then
        PHASE=stop
        if [ -n "$STOP_REQUESTED" ]; then
            plain_verdict interrupted "$STOP_REQUESTED during calibrate_hand_eye"; rc=130
        else
            echo "sort_cubes.sh: calibrate_hand_eye failed: $(tail -1 "$REPORT/log_calibrate_hand_eye.txt")" >&2
            plain_verdict calibration "calibrate_hand_eye --live failed (see log_calibrate_hand_eye.txt)"; rc=3
        fi
        stop_nodes 5 "${NAMES[@]}"
        exit $rc
    fi
    grep -E "^(cube to pick|grip check after the lift|the held cube in the gripper)" \
        "$REPORT/log_calibrate_hand_eye.txt" | sed 's/^/    /'
    python "$ROOT/scripts/calibration_error.py" --dir "$REPORT/calibration" --out "$REPORT/calibration.json" \
        | sed 's/^/sort_cubes.sh: /'
    if ! python "$ROOT/scripts/make_cell.py" --scene "$SCENE" --camera-info "$INFO" --hand-eye "$HANDEYE" \
            --out "$CELL" --present-boxes-only > "$REPORT/log_make_cell.txt" 2>&1; then   # the cell file with the measured pose
        echo "sort_cubes.sh: could not write the run's cell file $CELL: $(tail -1 "$REPORT/log_make_cell.txt")" >&2
        PHASE=stop; plain_verdict calibration "could not write the cell file with the calibrated files"
        stop_nodes 5 "${NAMES[@]}"; exit 3
    fi
    touch -r "$INFO" "$CELL"
fi
start detector cube_sorter_vision marker_detector_node --ros-args --params-file "$P/marker_detector_node.yaml" \
    -p cell_file:="$CELL" -p frame_log:="$REPORT/detections.jsonl" "${sim[@]}"
if [ $REAL = 1 ] || [ $TWIN = 1 ]; then   # the pre-flight, before anything moves; then ask, then robot_node (it homes)
    ros2 run cube_sorter_planner preflight --cell "$CELL" --tty "$TTY_DEV" 2>&1 | tee "$REPORT/log_preflight.txt"
    if [ "${PIPESTATUS[0]}" != 0 ] || [ -n "$STOP_REQUESTED" ]; then
        PHASE=stop
        why=$(grep "NOT READY" "$REPORT/log_preflight.txt" | tail -1)
        plain_verdict preflight "${why:-the pre-flight did not finish}"
        echo "sort_cubes.sh: the cell is not ready: nothing moved (log_preflight.txt)" >&2
        stop_nodes 5 "${NAMES[@]}"; exit 4
    fi
    if [ $YES = 0 ]; then
        answer=""
        if [ -r /dev/tty ] && { exec 3</dev/tty; } 2>/dev/null; then
            read -r -u 3 -p "sort_cubes.sh: the arm will home, then sort the cubes; keep clear of it. Go? [y/N] " answer
            exec 3<&-
        else
            echo "sort_cubes.sh: no terminal to ask whether the arm may move: give --yes" >&2
        fi
        case $answer in
            y|Y|yes) ;;
            *) PHASE=stop; plain_verdict declined "the operator did not say yes before the first motion"
               echo "sort_cubes.sh: not started: nothing moved" >&2; stop_nodes 5 "${NAMES[@]}"; exit 4 ;;
        esac
    fi
    start robot cube_sorter_robot robot_node --ros-args --params-file "$P/robot_node.yaml" \
        -p backend:=crs97 -p tty_dev:="$TTY_DEV" ${sim[@]+"${sim[@]}"}
fi
start planner cube_sorter_planner planner_node --ros-args --params-file "$P/planner_node.yaml" \
    -p cell_file:="$CELL" "${sim[@]}"
start coordinator cube_sorter_planner coordinator_node --ros-args --params-file "$P/coordinator_node.yaml" \
    -p cell_file:="$CELL" -p report_dir:="$REPORT" "${sim[@]}"

# progress: the coordinator's transitions and cubes, as they happen
t0=$(date +%s%3N)
tail -n +1 -F --pid=$$ "${LOG[coordinator]}" 2>/dev/null | grep --line-buffered -E '\[(INIT|PHOTO|BOXES|LAYER|ORDER|SORT_CUBE|DONE|ERROR)\]|placed in box|skipped|closed on nothing' \
    | sed -u -E 's/^\[[A-Z]+\] \[[0-9.]+\] \[coordinator_node\]: //' &
tailer=$!

# supervision: until the coordinator ends the run, or the run must stop (the coordinator looked at
# first: at its end a node that dies with it is no reason to start that one again)
WATCH=(coordinator robot camera detector planner)
[ $TWIN = 1 ] && WATCH+=(twin)
# robot_node is started again only once the coordinator can have seen it gone (robot/status silent
# for its robot_silence_s, plus 1 s): back sooner, it looks alive, and the coordinator waits for the
# motion the dead one was running (move_timeout_s) instead of recovering (ERROR, home, a fresh photo)
silence=$(awk '$1 == "robot_silence_s:" { print $2 }' "$P/coordinator_node.yaml")
[[ $silence =~ ^[0-9]{1,9}([.][0-9]+)?$ ]] || silence=2
declare -A DELAY=([robot]=$(( $(ms_of "$silence") + 1000 )) [twin]=$(( $(ms_of "$silence") + 1000 ))) DUE=()
ending="" why=""
while [ -z "$ending" ]; do
    if [ -n "$STOP_REQUESTED" ]; then ending=interrupted why="$STOP_REQUESTED"; break; fi
    elapsed=$(( $(date +%s%3N) - t0 ))
    if [ -n "$RESTART_AFTER_MS" ] && [ "$elapsed" -ge "$RESTART_AFTER_MS" ]; then
        echo "sort_cubes.sh: stopping the coordinator mid-run (--restart-coordinator-after), then starting it again"
        stop_nodes 5 coordinator
        wait "${PID[coordinator]}" 2>/dev/null || true
        RESTART_AFTER_MS=""
        launch coordinator
        continue
    fi
    for n in "${WATCH[@]}"; do
        if [ -n "${DUE[$n]:-}" ]; then   # a restart that waits for its time
            if [ "$elapsed" -ge "${DUE[$n]}" ]; then unset "DUE[$n]"; launch "$n"; fi
            continue
        fi
        alive "$n" && continue
        status=0
        wait "${PID[$n]}" 2>/dev/null || status=$?
        if [ "$n" = coordinator ] && { [ $status = 0 ] || [ $status = 2 ]; }; then
            state=$(coordinator_state)   # its end, not a stop by someone else (that leaves INTERRUPTED)
            case $status-$state in
                0-DONE) ending=done why="the coordinator ended in DONE"; break ;;
                2-ERROR) ending=error why="the coordinator ended in ERROR"; break ;;
            esac
            if [ ! -f "$REPORT/run_report.json" ]; then   # its end, but no report (a full disk): not restarted
                [ $status = 0 ] && ending=done || ending=error
                why="the coordinator ended (exit status $status) but wrote no run_report.json (see ${LOG[coordinator]})"
                echo "sort_cubes.sh: $why" >&2
                break
            fi
        fi
        used=${RESTARTS[$n]}
        if [ "$used" -lt "$RESPAWN" ]; then
            RESTARTS[$n]=$((used + 1))
            delay=${DELAY[$n]:-0}
            tell_death "$n" "$status" "restarting it$([ "$delay" = 0 ] || echo " in $((delay / 1000)) s") ($((used + 1)) of --respawn $RESPAWN)"
            echo "=== sort_cubes.sh: $(exit_text "$status"); restart $((used + 1)) of ${EXE[$n]} ===" >> "${LOG[$n]}"
            if [ "$delay" = 0 ]; then launch "$n"; else DUE[$n]=$((elapsed + delay)); fi
        else
            tell_death "$n" "$status" "no restart left (--respawn $RESPAWN): stopping the run"
            ending=node_died why="${EXE[$n]} died ($(exit_text "$status")) with no restart left"
            break
        fi
    done
    [ -z "$ending" ] || break
    if [ "$elapsed" -gt "$TIMEOUT_MS" ]; then
        echo "sort_cubes.sh: no end after $TIMEOUT s (--timeout): stopping" >&2
        ending=timeout why="no end after $TIMEOUT s (--timeout)"
        break
    fi
    sleep 0.2   # (the end of the run is seen within 0.2 s)
done

# the end: at an early one the coordinator first (it writes what it did so far), then robot_node
# writes the ground truth of that moment (the coordinator asks for it at DONE and ERROR)
PHASE=stop
sleep 0.3
pkill -P $$ -x tail 2>/dev/null || true   # the progress pipeline's tail (it ends with us anyway)
kill "$tailer" 2>/dev/null || true
case $ending in
    done|error) ;;
    *)
        echo "sort_cubes.sh: stopping the coordinator (SIGTERM: it writes run_report.json as INTERRUPTED)"
        stop_nodes 3 coordinator ;;
esac
if [ -z "$SIMULATOR" ]; then
    :   # --real: no simulator, no ground truth
elif [ "$ending" != done ] && [ "$ending" != error ] || [ ! -f "$REPORT/final_state.json" ]; then
    if alive "$SIMULATOR"; then
        q="'"
        request="{path: '${REPORT//$q/$q$q}/final_state.json', scene_name: ''}"
        if timeout -k 2 15 ros2 service call /sim/write_final_state cube_sorter_interfaces/srv/WriteFinalState \
                "$request" > "$REPORT/log_write_final_state.txt" 2>&1 \
                && grep -q "success=True" "$REPORT/log_write_final_state.txt"; then
            echo "sort_cubes.sh: ${EXE[$SIMULATOR]} wrote the ground truth of the end (sim/write_final_state)"
        else
            echo "sort_cubes.sh: ${EXE[$SIMULATOR]} did not write the ground truth (see $REPORT/log_write_final_state.txt)" >&2
        fi
    else
        echo "sort_cubes.sh: ${EXE[$SIMULATOR]} is not running: no ground truth of the end" >&2
    fi
fi
stop_nodes 5 "${NAMES[@]}"
wall_ms=$(( $(date +%s%3N) - t0 ))
restarted=""
for n in "${NAMES[@]}"; do restarted+="${EXE[$n]}=${RESTARTS[$n]} "; done

# the verdict, from the simulator's ground truth of this run only (a Ctrl-C now must not stop it)
trap '' INT TERM
seen_rc=2   # what the camera saw, per box, before and after (--real: the only verdict; --twin: beside the truth)
if [ $REAL = 1 ] || [ $TWIN = 1 ]; then
    python "$ROOT/scripts/seen_summary.py" --report "$REPORT" --cell "$CELL"; seen_rc=$?
fi
python - "$SCENE" "$REPORT" "$wall_ms" "$ending" "$why" "$restarted" "$REAL" "$seen_rc" <<'PY'
import json, sys
from pathlib import Path
from cube_sorter_robot.files import write_text_atomic
scene_file, report, wall, ending, why = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]) / 1000, sys.argv[4], sys.argv[5]
restarts = {k: int(v) for k, v in (item.split("=") for item in sys.argv[6].split())}
real, seen_rc = sys.argv[7] == "1", int(sys.argv[8])
run = json.loads((report / "run_report.json").read_text()) if (report / "run_report.json").exists() else {}
tail = {"restarts": restarts, "coordinator_final_state": run.get("final_state")}
if (report / "calibration.json").exists():   # --calibrate: the files' errors against the truth
    tail["calibration"] = json.loads((report / "calibration.json").read_text())
if (report / "seen_by_camera.json").exists():   # --real, --twin
    tail["seen_by_camera"] = json.loads((report / "seen_by_camera.json").read_text())
so_far = "" if ending == "done" else " so far"
print("---")
if any(restarts.values()):
    print("restarts: " + ", ".join(f"{k} {v}" for k, v in restarts.items() if v))
if real:
    # no ground truth on the real cell: done, and the last photo shows no cube outside the boxes
    success = ending == "done" and seen_rc == 0
    seen = tail.get("seen_by_camera", {}).get("after", {}).get("counts", {})
    left = seen.get("outside")
    message = ("by what the camera saw: no cube left outside the boxes" if success else
               f"by what the camera saw: {left} cube(s) left outside the boxes" if left else
               "the camera's last photo cannot say (no frame log)")
    doc = {"success": success, "ending": ending, "why": why, "ground_truth": False, "message": message, **tail}
    counts = run.get("counts") or {}
    print(f"summary: the coordinator counted {counts.get('sorted', 0)} sorted of {counts.get('cubes_seen', 0)} "
          f"seen (wall {wall:.0f} s); no ground truth on the real cell")
elif (report / "final_state.json").exists():
    from cube_sorter_robot.outcome import judge_files
    from cube_sorter_robot.scene import load_scene
    verdict = judge_files(load_scene(scene_file), report / "final_state.json")
    success = verdict.success and ending == "done"   # a complete run: the judge's success, as ever
    judged = verdict.to_dict()
    del judged["success"]
    doc = {"success": success, "ending": ending, "why": why, "ground_truth": True, "all_sorted": verdict.success,
           **judged, **tail}
    message = verdict.message
    sim = json.loads((report / "final_state.json").read_text())["sim_time"]
    print(f"summary: {verdict.sorted_count}/{len(verdict.cubes)} cubes in their box by ground truth{so_far} "
          f"({verdict.reachable_count} reachable, {verdict.lost} lost, {verdict.misplaced} misplaced)")
    simulator = "twin_world_node" if "twin_world_node" in restarts else "robot_node"   # its sim time
    since = f" since {simulator}'s last start" if restarts.get(simulator) else ""
    since += " (calibration included)" if "calibration" in tail else ""
    print(f"time: {sim:.1f} s simulated{since}, {wall:.0f} s wall (x{sim / max(wall, 1e-9):.1f} real time); "
          f"{60 * verdict.sorted_count / max(sim, 1e-9):.1f} cubes per simulated minute")
    ph = run.get("timings", {}).get("phases", {})
    if ph:
        print("phases (sim s / wall s): " + ", ".join(f"{k} {v['sim_s']:.1f}/{v['wall_s']:.1f}" for k, v in ph.items()))
else:
    success = False
    message = "no ground truth (no final_state.json from robot_node): what is in the boxes is unknown"
    doc = {"success": False, "ending": ending, "why": why, "ground_truth": False, "all_sorted": None,
           "message": message, **tail}
    counts = run.get("counts")
    belief = (f"; the coordinator counted {counts.get('sorted', 0)} sorted of {counts.get('cubes_seen', 0)} seen"
              if counts else "")
    print(f"summary: no ground truth{belief} (wall {wall:.0f} s)")
try:
    write_text_atomic(report / "verdict.json", json.dumps(doc, indent=2) + "\n")
except OSError as exc:
    success = False   # a verdict that cannot be kept is no success
    print(f"sort_cubes.sh: verdict.json not written: {exc.strerror or exc} ({report})")
if success:
    print(f"verdict: SUCCESS: {message}")
elif ending == "done":
    print(f"verdict: FAILURE: {message}")
else:
    print(f"verdict: FAILURE ({ending}: {why}){'; by ground truth: ' if doc.get('ground_truth') else ': '}{message}")
print(f"report: {report}")
sys.exit(0 if success else 1)
PY
verdict_rc=$?
case $ending in
    done) exit $verdict_rc ;;
    error) exit 2 ;;
    node_died) exit 3 ;;
    timeout) exit 124 ;;
    *) exit 130 ;;
esac
