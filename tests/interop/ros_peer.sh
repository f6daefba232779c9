#!/usr/bin/env bash
# `terramem node` checked from outside by an independent ROS 2 peer (tests/interop/ros_peer.py,
# Eclipse Cyclone DDS through the `cyclonedds` Python package), on private ROS_DOMAIN_IDs.
#
# usage: ros_peer.sh BIN OUTDIR
#
#   BIN     the terramem binary
#   OUTDIR  where the drive, bank, reference and every log go (made; emptied first)
#
# 1. sim time, the peer plays: a 20 s simulated drive, a bank replayed from it, the
#    reference `terramem run --learn off --out`; `terramem node --robot DRIVE --learn off
#    --ros-args -p use_sim_time:=true`; ros_peer.py publishes the drive (+ /clock) and checks
#    predictions, a late-joined costmap against the reference, the other outputs and
#    /diagnostics; the node is stopped with SIGINT and must exit 0.
# 2. wall time, terramem plays: `terramem node --bank B --learn off` (no --robot, no sim
#    time) and `terramem play DRIVE` on another domain, with ros_peer.py --listen-only
#    (predictions counted, a late costmap reader); the node again stopped with SIGINT, exit 0.
#
# Environment: PYTHON (default target/ci-venv/bin/python, else python3) with
# tests/interop/requirements.txt installed; ROS_PEER_DOMAIN (the first domain, default 90-98
# from the shell's pid; the second is the next one); SEED (the drive's, default 5).
# CYCLONEDDS_URI is left as the caller set it: Cyclone's defaults discover RustDDS here.
set -euo pipefail

if [[ $# -ne 2 ]]; then
    echo "usage: $0 BIN OUTDIR" >&2
    exit 2
fi
BIN=$1
OUT=$2
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
if [[ -z "${PYTHON:-}" ]]; then
    if [[ -x "$REPO/target/ci-venv/bin/python" ]]; then PYTHON=$REPO/target/ci-venv/bin/python; else PYTHON=python3; fi
fi
SEED=${SEED:-5}
D1=${ROS_PEER_DOMAIN:-$((90 + ($$ % 5) * 2))}
D2=$((D1 + 1))
[[ -x "$BIN" ]] || { echo "$0: $BIN is not an executable" >&2; exit 2; }
BIN=$(cd "$(dirname "$BIN")" && pwd)/$(basename "$BIN")
"$PYTHON" -c 'import cyclonedds, mcap_ros2, numpy' 2>/dev/null || {
    echo "$0: $PYTHON cannot import cyclonedds, mcap_ros2, numpy (pip install -r $HERE/requirements.txt)" >&2
    exit 2
}
[[ -n "$OUT" && "$OUT" != "/" ]] || { echo "$0: refusing OUTDIR '$OUT'" >&2; exit 2; }
rm -rf "$OUT" && mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
PEER=$HERE/ros_peer.py

t0=$SECONDS
step() { echo "== [$((SECONDS - t0)) s] $*" >&2; }

# every process started here, stopped on the way out: the nodes with SIGINT (they checkpoint
# and exit; a second signal would abort that), the others with SIGTERM (a background job of
# a script ignores SIGINT); anything still alive 5 s later is killed
PIDS=()
declare -A STOP_SIG=()
track() { PIDS+=("$1"); STOP_SIG[$1]=$2; }
forget() { local keep=() p; for p in "${PIDS[@]}"; do [[ $p == "$1" ]] || keep+=("$p"); done; PIDS=("${keep[@]}"); }
cleanup() {
    local rc=$? pid
    trap - INT TERM
    for pid in "${PIDS[@]}"; do
        kill -0 "$pid" 2>/dev/null && kill "-${STOP_SIG[$pid]}" "$pid" 2>/dev/null || true
    done
    for pid in "${PIDS[@]}"; do
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        if kill -0 "$pid" 2>/dev/null; then
            echo "$0: pid $pid still alive 5 s after SIG${STOP_SIG[$pid]}: killed" >&2
            kill -KILL "$pid" 2>/dev/null || true
        fi
    done
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# start_node LOG DOMAIN ARGS...: the node in the background, waited for until it is up;
# sets NODE_PID
start_node() {
    local log=$1 domain=$2
    shift 2
    ROS_DOMAIN_ID=$domain "$BIN" node "$@" > "$log.out" 2> "$log.err" &
    NODE_PID=$!
    track "$NODE_PID" INT
    for _ in $(seq 300); do
        grep -q "up on ROS_DOMAIN_ID $domain" "$log.err" && return 0
        kill -0 "$NODE_PID" 2>/dev/null || break
        sleep 0.1
    done
    echo "$0: the node did not come up on ROS_DOMAIN_ID $domain:" >&2
    tail -20 "$log.err" >&2
    exit 1
}

# stop_node LOG: SIGINT, then its exit status must be 0 (within 30 s)
stop_node() {
    local log=$1 rc=0
    kill -INT "$NODE_PID"
    for _ in $(seq 300); do kill -0 "$NODE_PID" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$NODE_PID" 2>/dev/null; then
        echo "$0: the node ignored SIGINT for 30 s" >&2
        tail -20 "$log.err" >&2
        exit 1
    fi
    wait "$NODE_PID" || rc=$?
    forget "$NODE_PID"
    if [[ $rc -ne 0 ]]; then
        echo "$0: the node exited $rc after SIGINT:" >&2
        tail -20 "$log.err" >&2
        exit 1
    fi
    echo "node stopped by SIGINT, exit 0: $(tail -1 "$log.err")" >&2
}

DRIVE=$OUT/drive.mcap
BANK=$OUT/bank
step "a 20 s drive (seed $SEED), its bank, the reference run"
"$BIN" simulate --out "$DRIVE" --seconds 20 --seed "$SEED" > "$OUT/simulate.log" 2>&1
"$BIN" replay "$DRIVE" --bank "$BANK" > "$OUT/replay.log" 2>&1
"$BIN" run "$DRIVE" --bank "$BANK" --learn off --out "$OUT/run.mcap" --predictions "$OUT/run.jsonl" > "$OUT/run.log" 2>&1

step "1. node (sim time) on ROS_DOMAIN_ID $D1, the cyclonedds peer plays the drive"
start_node "$OUT/node-sim" "$D1" --robot "$DRIVE" --bank "$BANK" --learn off \
    --predictions "$OUT/node-sim.jsonl" --ros-args -p use_sim_time:=true
# (in the background, waited for: a signal to this script is acted on at once)
"$PYTHON" "$PEER" --drive "$DRIVE" --reference "$OUT/run.mcap" --domain "$D1" --late-join-s 5 \
    > "$OUT/peer-sim.log" 2>&1 &
PEER_PID=$!
track "$PEER_PID" TERM
rc=0
wait "$PEER_PID" || rc=$?
forget "$PEER_PID"
cat "$OUT/peer-sim.log"
[[ $rc -eq 0 ]] || { echo "$0: the peer failed ($rc) against the sim-time node" >&2; exit 1; }
stop_node "$OUT/node-sim"
echo "node's --predictions: $(wc -l < "$OUT/node-sim.jsonl") lines" >&2

step "2. node (wall time, default robot) on ROS_DOMAIN_ID $D2, terramem play, the peer listens"
start_node "$OUT/node-wall" "$D2" --bank "$BANK" --learn off
"$PYTHON" "$PEER" --listen-only --drive "$DRIVE" --reference "$OUT/run.mcap" --domain "$D2" \
    --late-join-s 5 --timeout-s 60 > "$OUT/peer-listen.log" 2>&1 &
LISTEN_PID=$!
track "$LISTEN_PID" TERM
ROS_DOMAIN_ID=$D2 "$BIN" play "$DRIVE" --delay 1 > "$OUT/play.log" 2>&1 &
PLAY_PID=$!
track "$PLAY_PID" INT
rc=0
wait "$PLAY_PID" || rc=$?
forget "$PLAY_PID"
[[ $rc -eq 0 ]] || { echo "$0: terramem play exited $rc:" >&2; tail -20 "$OUT/play.log" >&2; exit 1; }
rc=0
wait "$LISTEN_PID" || rc=$?
forget "$LISTEN_PID"
cat "$OUT/peer-listen.log"
[[ $rc -eq 0 ]] || { echo "$0: the listening peer failed ($rc)" >&2; exit 1; }
stop_node "$OUT/node-wall"

step "ros_peer: both checks passed"
