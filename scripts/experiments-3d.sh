#!/usr/bin/env bash
# Regenerates the 3-D tables of docs/experiments.md (docs/results/campaigns-3d.*): every
# scenario, the co-altitude ones and those at altitude, flown in the 3-D model's world
# (config/model-3d.toml: its NMAC cylinder, direct release and vertical loop) by the
# unequipped aircraft, the rule-based controller, the plane policies (L/R/N flight and
# informed, --across-models), the 3-D policy, and the vertical rule written as a graph for the
# 3-D policy's sensor (scripts/plots/vertical_rule.py: climb or descend away from a closing
# intruder predicted just below or above; not shipped, a yardstick for the solver).
# Usage: scripts/experiments-3d.sh [ENCOUNTERS_IDEAL] [ENCOUNTERS_MULTICOPTER]
# Then the crossing-angle sweep in that world for the plane and 3-D policies
# (docs/results/sweep-3d-compare.*).
# CONTROLLERS="mcvi-3d vertical-rule" scripts/experiments-3d.sh re-flies only those controllers
# and keeps the other rows of docs/results/campaigns-3d.jsonl (e.g. after a new 3-D policy:
# the plane controllers never leave the mission's altitude, so the 3-D model's release and
# floor settings do not change their flights).
set -euo pipefail
cd "$(dirname "$0")/.."
ideal=${1:-1000000}
multicopter=${2:-100000}
out=docs/results
mkdir -p "$out"
cargo build --release --locked --quiet
bin=${CARGO_TARGET_DIR:-target}/release/px4-cas
world=(--model config/model-3d.toml)
python3 scripts/plots/vertical_rule.py policies/3d.json "$out/vertical-rule.json"

runs="$out/campaigns-3d.jsonl"
fresh=$(mktemp)
trap 'rm -f "$fresh"' EXIT
for v in ideal multicopter; do
  n=$ideal; [ "$v" = multicopter ] && n=$multicopter
  for s in opposite random head-on crossing overtaking circling intercepting two-intruders \
    fast-crossing overtaken three-intruders altitude-offset climbing-through pursuing-3d; do
    for c in ${CONTROLLERS:-unequipped rule-based mcvi-flight mcvi-informed mcvi-3d vertical-rule}; do
      case $c in
        mcvi-3d) extra=(--controller mcvi --policy policies/3d.json) ;;
        vertical-rule) extra=(--controller mcvi --policy "$out/vertical-rule.json") ;;
        mcvi-*) extra=(--controller mcvi --policy "policies/${c#mcvi-}.json" --across-models) ;;
        *) extra=(--controller "$c") ;;
      esac
      "$bin" sim campaign --vehicle "$v" --scenario "$s" "${world[@]}" "${extra[@]}" \
        --encounters "$n" --json 2>/dev/null |
        python3 -c 'import json,sys; r=json.load(sys.stdin); r["controller"]=sys.argv[1]; print(json.dumps(r))' "$c" >> "$fresh"
    done
  done
done
if [ -n "${CONTROLLERS:-}" ]; then
  # The fresh rows replace the old ones of the same vehicle, scenario and controller, in place.
  python3 - "$runs" "$fresh" <<'PY'
import json, sys
key = lambda r: (r["vehicle"], r["scenario"], r["controller"])
fresh = {key(r): r for r in map(json.loads, open(sys.argv[2]))}
old = [json.loads(l) for l in open(sys.argv[1])]
missing = set(fresh) - {key(r) for r in old}
if missing:
    sys.exit(f"{sys.argv[1]} has no rows for {sorted(missing)}: run without CONTROLLERS")
with open(sys.argv[1], "w") as f:
    for r in old:
        f.write(json.dumps(fresh.get(key(r), r)) + "\n")
PY
else
  cp "$fresh" "$runs"
fi
python3 scripts/plots/campaign_table.py "$runs" > "$out/campaigns-3d.md"
echo "wrote $out/campaigns-3d.md"

# The crossing-angle sweep in the same world, 5° steps, 10,000 encounters per angle and
# controller: the plane policies (--across-models) and the 3-D policy on one plot.
for p in flight informed 3d; do
  across=(--across-models); [ "$p" = 3d ] && across=()
  "$bin" sim sweep --encounters 10000 --step-deg 5 --policy "policies/$p.json" "${world[@]}" \
    "${across[@]}" --out "$out/sweep5-3d-world-$p" --json > /dev/null 2>&1
done
python3 scripts/plots/sweep_compare.py "$out/sweep-3d-compare.svg" "$out/sweep-3d-compare.md" \
  "flight policy (L/R/N)=$out/sweep5-3d-world-flight/sweep.json" \
  "informed policy=$out/sweep5-3d-world-informed/sweep.json" \
  "3-D policy=$out/sweep5-3d-world-3d/sweep.json"
echo "wrote $out/sweep-3d-compare.md"
