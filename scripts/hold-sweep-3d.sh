#!/usr/bin/env bash
# The 3-D policy's graph flown with the release's altitude held within 5, 6, 7, 8 and 10 m of
# a detected intruder (config/model-3d.toml's vertical.hold_altitude_within_m; the shipped
# value is 10), every scenario, 200,000 ideal and 20,000 multicopter encounters a row, seed
# 2026: docs/results/hold-sweep-3d.jsonl and the table in docs/experiments.md ("The third
# dimension"). About 6 minutes on 2 cores.
# Usage: scripts/hold-sweep-3d.sh [ENCOUNTERS_IDEAL] [ENCOUNTERS_MULTICOPTER]
set -euo pipefail
cd "$(dirname "$0")/.."
ideal=${1:-200000}
multicopter=${2:-20000}
cargo build --release --locked --quiet
bin=${CARGO_TARGET_DIR:-target}/release/px4-cas
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
out=docs/results/hold-sweep-3d.jsonl
: > "$out"
for v in ideal multicopter; do
  n=$ideal; [ "$v" = multicopter ] && n=$multicopter
  for s in opposite random head-on crossing overtaking circling intercepting two-intruders \
    fast-crossing overtaken three-intruders altitude-offset climbing-through pursuing-3d; do
    for w in 5.0 6.0 7.0 8.0 10.0; do
      sed "s/^hold_altitude_within_m = .*/hold_altitude_within_m = $w/" config/model-3d.toml \
        > "$work/model-$w.toml"
      "$bin" sim campaign --vehicle "$v" --scenario "$s" --model "$work/model-$w.toml" \
        --controller mcvi --policy policies/3d.json --across-models --encounters "$n" --json \
        2>/dev/null |
        python3 -c 'import json,sys; r=json.load(sys.stdin); r["hold_altitude_within_m"]=float(sys.argv[1]); print(json.dumps(r))' "$w" >> "$out"
    done
  done
done
echo "wrote $out"
