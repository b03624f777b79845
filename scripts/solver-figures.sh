#!/usr/bin/env bash
# Regenerates the solver's figures in docs/solver.md (docs/results/solver/): the value of
# the graph a solve returns after 5, 10, 30, 60 and 120 s on both shipped models, judged by
# `policy compare` on the same encounters as the shipped policies, and the Tiger family
# against its exact optima. Timed solves depend on the machine: run it on an idle one.
# Usage: scripts/solver-figures.sh [RUNS]   (paired encounters per comparison, 1000000)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-1000000}
out=docs/results/solver
mkdir -p "$out"
cargo build --release --locked --quiet --bins --examples
bin=${CARGO_TARGET_DIR:-target}/release/px4-cas
# The timed solves are kept for inspection (policy info, policy compare) under target/.
work=target/solver-figures
mkdir -p "$work"
# The shipped settings, stopped by the clock only.
sed 's/^max_iterations.*/max_iterations = 1000000/' config/solver.toml > "$work/solver.toml"

for model in model model-flight; do
  policies=()
  : > "$out/$model-solves.jsonl"
  for t in 5 10 30 60 120; do
    p="$work/$model-${t}s.json"
    "$bin" solve --model "config/$model.toml" --solver "$work/solver.toml" --time-limit "$t" \
      --out "$p" --json |
      python3 -c 'import json,sys; r=json.load(sys.stdin); r.pop("history"); r["time_limit_s"]=int(sys.argv[1]); print(json.dumps(r))' "$t" \
      >> "$out/$model-solves.jsonl"
    policies+=("$p")
  done
  "$bin" policy compare policies/default.json policies/flight.json "${policies[@]}" \
    --model "config/$model.toml" --across-models --runs "$runs" --json > "$out/$model-compare.json"
done
"${CARGO_TARGET_DIR:-target}"/release/examples/tiger --family --json > "$out/tiger-family.json"
echo "wrote $out"
