#!/usr/bin/env bash
# Regenerates every figure and table in docs/experiments.md (docs/results/) from the
# shipped policy and configs: the paper's experiments on both vehicle models, the
# crossing-angle sweep, and a campaign for every scenario and controller.
# Usage: scripts/experiments.sh [ENCOUNTERS_IDEAL] [ENCOUNTERS_MULTICOPTER]
set -euo pipefail
cd "$(dirname "$0")/.."
ideal=${1:-1000000}
multicopter=${2:-100000}
out=docs/results
mkdir -p "$out"
cargo build --release --locked --quiet
bin=target/release/px4-cas

flight=(--policy policies/flight.json --model config/model-flight.toml)
informed=(--policy policies/informed.json --model config/model-informed.toml)
for v in ideal multicopter; do
  "$bin" sim paper --vehicle "$v" --out "$out/paper-$v" --json > /dev/null
  "$bin" sim paper --vehicle "$v" "${flight[@]}" --out "$out/paper-flight-$v" --json > /dev/null
done
"$bin" sim sweep --encounters 10000 --out "$out/sweep" --json > /dev/null
"$bin" sim sweep --encounters 10000 "${flight[@]}" --out "$out/sweep-flight" --json > /dev/null
# Every controller at 5° steps on one plot: unequipped, rule-based, the L/R/N flight policy and
# the informed policy (scripts/plots/sweep_compare.py).
for p in flight informed; do
  "$bin" sim sweep --encounters 10000 --step-deg 5 --policy "policies/$p.json" \
    --model "config/model-$p.toml" --out "$out/sweep5-$p" --json > /dev/null
done
python3 scripts/plots/sweep_compare.py "$out/sweep-compare.svg" "$out/sweep-compare.md" \
  "flight policy (L/R/N)=$out/sweep5-flight/sweep.json" "informed policy=$out/sweep5-informed/sweep.json"

runs="$out/campaigns.jsonl"
: > "$runs"
for v in ideal multicopter; do
  n=$ideal; [ "$v" = multicopter ] && n=$multicopter
  for s in opposite random head-on crossing overtaking circling intercepting two-intruders \
    fast-crossing overtaken three-intruders; do
    for c in unequipped rule-based mcvi mcvi-flight mcvi-informed; do
      extra=(); name=$c
      [ "$c" = mcvi-flight ] && { extra=("${flight[@]}"); c=mcvi; }
      [ "$c" = mcvi-informed ] && { extra=("${informed[@]}"); c=mcvi; }
      "$bin" sim campaign --vehicle "$v" --scenario "$s" --controller "$c" "${extra[@]}" \
        --encounters "$n" --json 2>/dev/null |
        python3 -c 'import json,sys; r=json.load(sys.stdin); r["controller"]=sys.argv[1]; print(json.dumps(r))' "$name" >> "$runs"
    done
  done
done

python3 scripts/plots/campaign_table.py "$runs" > "$out/campaigns.md"
echo "wrote $out"
