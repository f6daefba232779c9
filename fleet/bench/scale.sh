#!/usr/bin/env bash
# The fleet's scale figures in the README: N simulated drives (320x240, 20 s, over 10 sites)
# built into one bank by a 2-worker local Ray cluster (python -m terramem_fleet) against one
# `terramem replay` of the same drives on this machine; then the reduce's peak memory
# (`terramem merge`) over the first 20 and over all N partial banks, with the default sample
# (40,000 chips, which 20 short drives do not fill) and with a 10,000-chip sample (which both
# fill).
#   fleet/bench/scale.sh [N=200] [DIR=target/fleet-scale]
# Needs target/release/terramem (cargo build --release) and terramem_fleet installed in
# $PYTHON (default python3). The drives are made once and kept in DIR/logs.
set -euo pipefail
N="${1:-200}"
DIR="${2:-target/fleet-scale}"
BIN="${TERRAMEM_BIN:-target/release/terramem}"
PY="${PYTHON:-python3}"
mkdir -p "$DIR/logs" "$DIR/parts"
for i in $(seq 1 "$N"); do
  log="$DIR/logs/drive-$(printf %04d "$i").mcap"
  if [ ! -f "$log" ]; then
    "$BIN" simulate --out "$log" --seconds 20 --seed "$i" --world-seed $((500 + i % 10)) \
      --size 320x240 >/dev/null 2>&1
  fi
done
echo "drives: $N in $DIR/logs ($(du -sh "$DIR/logs" | cut -f1))"

rm -rf "$DIR/replay-bank" "$DIR/fleet-bank"
start=$(date +%s.%N)
"$BIN" replay "$DIR"/logs/*.mcap --bank "$DIR/replay-bank" 2>"$DIR/replay.err"
replay_s=$(echo "$(date +%s.%N) - $start" | bc)

start=$(date +%s.%N)
"$PY" -m terramem_fleet build --logs "$DIR/logs" --bank "$DIR/fleet-bank" --num-cpus 2 \
  --terramem "$BIN" --json "$DIR/fleet.json" --quiet >"$DIR/fleet.out" 2>"$DIR/fleet.err"
fleet_s=$(echo "$(date +%s.%N) - $start" | bc)

for log in "$DIR"/logs/*.mcap; do
  part="$DIR/parts/$(basename "$log" .mcap).tmpart"
  [ -f "$part" ] || "$BIN" replay "$log" --partial "$part" 2>/dev/null
done
mapfile -t parts < <(ls "$DIR"/parts/*.tmpart)
peak() { /usr/bin/time -f %M "$BIN" merge "$@" --partial "$DIR/merged.tmpart" 2>&1 >/dev/null | tail -1; }
rss20=$(peak "${parts[@]:0:20}")
rssN=$(peak "${parts[@]}")
rss20s=$(peak "${parts[@]:0:20}" --max-chips 10000)
rssNs=$(peak "${parts[@]}" --max-chips 10000)

printf '%-44s %10s %14s\n' "build of $N drives" "wall (s)" "drives/min"
printf '%-44s %10.1f %14.1f\n' "terramem replay (one process)" "$replay_s" "$(echo "$N * 60 / $replay_s" | bc -l)"
printf '%-44s %10.1f %14.1f\n' "terramem_fleet, local Ray, 2 workers" "$fleet_s" "$(echo "$N * 60 / $fleet_s" | bc -l)"
printf '%-44s %10s %14s\n' "reduce (terramem merge), peak RSS (MiB)" "40k sample" "10k sample"
printf '%-44s %10.1f %14.1f\n' "20 partial banks" "$(echo "$rss20 / 1024" | bc -l)" "$(echo "$rss20s / 1024" | bc -l)"
printf '%-44s %10.1f %14.1f\n' "$N partial banks" "$(echo "$rssN / 1024" | bc -l)" "$(echo "$rssNs / 1024" | bc -l)"
