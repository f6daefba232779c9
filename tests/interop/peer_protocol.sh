#!/usr/bin/env bash
# The peer model (tests/interop/peer_hgb.py: scikit-learn's HistGradientBoostingRegressor)
# against terramem's bank, on the drives of a `terramem paper` run.
#
# usage: peer_protocol.sh BIN DIR TEXTURES VENV_PY [new-world|same-site]
#
#   BIN       the terramem binary
#   DIR       a folder where `terramem paper --dir DIR [--companion C]` has already run: it
#             holds train-1..5.mcap and the companions, test-1..5.mcap (same-site) or
#             test-new-1..5.mcap (new-world), each with its .truth.json
#   TEXTURES  the photos the drives were made with (only named in the hint when drives
#             are missing: the drives are not remade here)
#   VENV_PY   a Python with tests/interop/requirements.txt installed
#   companion new-world (default) or same-site
#
# Steps: `terramem chips` over the training drives (every 5th frame, as replay reads them)
# and over the companions (every frame, as eval scores them: the same chips); the bank the
# paper left (DIR/bank-200, used when its provenance is exactly the training drives; the
# current `terramem paper` leaves none), else `terramem replay` of the training drives to
# DIR/peer/bank (clusters 200, seed 1, as the paper; --learner tree when tree is
# scored); `terramem eval --json` of that bank on the companions for each learner in
# $LEARNERS (default "fcm tree"); then peer_hgb.py with one --bank-eval per learner. Everything it writes goes in
# DIR/peer/ (the peer's figures: DIR/peer/peer-COMPANION.json).
#
# Environment: LEARNERS (default "fcm tree"), SEED (peer random_state, default 0),
# TEST_EVERY (the companions' frame step for chips, default 1),
# REPLAY=1 to build a fresh bank even when the paper's is usable.
set -euo pipefail

if [[ $# -lt 4 || $# -gt 5 ]]; then
    echo "usage: $0 BIN DIR TEXTURES VENV_PY [new-world|same-site]" >&2
    exit 2
fi
BIN=$1
DIR=$2
TEXTURES=$3
PY=$4
COMPANION=${5:-new-world}
LEARNERS=${LEARNERS:-fcm tree}
SEED=${SEED:-0}
TEST_EVERY=${TEST_EVERY:-1}
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)

case "$COMPANION" in
    new-world) TAG=test-new ;;
    same-site) TAG=test ;;
    *) echo "$0: companion must be new-world or same-site, not '$COMPANION'" >&2; exit 2 ;;
esac
[[ -x "$BIN" ]] || { echo "$0: $BIN is not an executable" >&2; exit 2; }
[[ -d "$DIR" ]] || { echo "$0: $DIR is not a folder" >&2; exit 2; }
"$PY" -c 'import sklearn' 2>/dev/null || {
    echo "$0: $PY cannot import sklearn (pip install -r $HERE/requirements.txt)" >&2; exit 2; }

TRAIN=()
TEST=()
for k in 1 2 3 4 5; do
    TRAIN+=("$DIR/train-$k.mcap")
    TEST+=("$DIR/$TAG-$k.mcap")
done
for f in "${TRAIN[@]}" "${TEST[@]}"; do
    if [[ ! -f "$f" ]]; then
        echo "$0: $f is missing; make the drives first:" >&2
        echo "  $BIN paper --dir $DIR --textures $TEXTURES --companion $COMPANION" >&2
        exit 2
    fi
done

OUT=$DIR/peer
mkdir -p "$OUT"
t0=$SECONDS
step() { echo "== [$((SECONDS - t0)) s] $*" >&2; }

step "chips: training drives"
"$BIN" chips "${TRAIN[@]}" --out "$OUT/train-chips.csv"
step "chips: $COMPANION companion drives"
# every frame (`terramem eval`'s default), so the peer is scored on the chips eval scores
"$BIN" chips "${TEST[@]}" --every "$TEST_EVERY" --out "$OUT/$TAG-chips.csv"

# The paper's bank, when it was built from exactly these training drives and still loads.
BANK=
PAPER_BANK=$DIR/bank-200
if [[ "${REPLAY:-0}" != 1 && -f "$PAPER_BANK/bank.json" ]]; then
    if "$PY" - "$PAPER_BANK/bank.json" "${TRAIN[@]}" <<'EOF'
import json, os, sys
bank = json.load(open(sys.argv[1]))
logs = sorted(os.path.basename(p["log"]) for p in bank.get("provenance", []))
want = sorted(os.path.basename(p) for p in sys.argv[2:])
sys.exit(0 if logs == want else 1)
EOF
    then
        BANK=$PAPER_BANK
        step "bank: reusing the paper's $BANK (provenance: the five training drives)"
    else
        step "bank: $PAPER_BANK is not from these training drives; building one"
    fi
fi
if [[ -z "$BANK" ]]; then
    BANK=$OUT/bank
    step "replay: training drives -> $BANK"
    rm -rf "$BANK"
    # the tree learner needs a bank built with it (such a bank serves FCM too), as the
    # paper builds its own
    REPLAY_LEARNER=fcm
    [[ " $LEARNERS " == *" tree "* ]] && REPLAY_LEARNER=tree
    "$BIN" replay "${TRAIN[@]}" --bank "$BANK" --learner "$REPLAY_LEARNER"
fi

EVAL_ARGS=()
for learner in $LEARNERS; do
    step "eval: $BANK, learner $learner, on the companions"
    if ! "$BIN" eval --bank "$BANK" --learner "$learner" "${TEST[@]}" --json \
        >"$OUT/eval-$TAG-$learner.json"; then
        echo "$0: terramem eval of $BANK (learner $learner) failed" >&2
        [[ "$BANK" == "$PAPER_BANK" ]] && echo "  (REPLAY=1 builds a fresh bank instead)" >&2
        exit 1
    fi
    EVAL_ARGS+=(--bank-eval "$learner=$OUT/eval-$TAG-$learner.json")
done

step "peer: HistGradientBoostingRegressor"
"$PY" "$HERE/peer_hgb.py" \
    --train-chips "$OUT/train-chips.csv" \
    --test-chips "$OUT/$TAG-chips.csv" \
    "${EVAL_ARGS[@]}" \
    --json "$OUT/peer-$COMPANION.json" \
    --seed "$SEED"
step "done: $OUT/peer-$COMPANION.json"
