#!/usr/bin/env bash
# Peak memory and throughput of `sim campaign` against the number of encounters: the
# benchmark behind docs/experiments.md, "Campaigns at scale". Each size is flown by this
# checkout's release binary and, when BASELINE is given (another build of px4-cas, e.g. an
# older commit's), by it too, alternately, so both see the same machine load.
# Usage: scripts/campaign-scale.sh [--baseline BIN [--baseline-max N]] [SIZES...]
#   (default sizes 100000 1000000 10000000; sizes above N are flown by this checkout only,
#   e.g. where the baseline would need more memory than the machine has)
# Writes docs/results/scale/scale.jsonl and scale.md.
set -euo pipefail
cd "$(dirname "$0")/.."
baseline=
baseline_max=
if [ "${1:-}" = --baseline ]; then baseline=$2; shift 2; fi
if [ "${1:-}" = --baseline-max ]; then baseline_max=$2; shift 2; fi
sizes=("${@:-100000 1000000 10000000}")
read -r -a sizes <<< "${sizes[*]}"
cargo build --release --locked --quiet
out=docs/results/scale
mkdir -p "$out"
runs="$out/scale.jsonl"
: > "$runs"
campaign=(sim campaign --scenario random --controller mcvi --seed 2026 --json)
measure() { # LABEL BIN N: one run, peak RSS by GNU time (the baseline may not report it)
  /usr/bin/time -f '%M' -o "$out/.rss" "$2" "${campaign[@]}" --encounters "$3" > "$out/.run.json" 2>/dev/null
  python3 - "$1" "$3" "$(cat "$out/.rss")" "$out/.run.json" >> "$runs" <<'PY'
import json, sys
label, n, rss_kib, path = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
r = json.load(open(path))
print(json.dumps({"binary": label, "encounters": n, "peak_rss_mib": rss_kib / 1024,
                  "seconds": r["seconds"], "encounters_per_s": r["encounters_per_s"],
                  "nmac_count": r["nmac"]["count"]}))
PY
}
for n in "${sizes[@]}"; do
  if [ -n "$baseline" ] && { [ -z "$baseline_max" ] || [ "$n" -le "$baseline_max" ]; }; then
    measure baseline "$baseline" "$n"
    tail -n 1 "$runs" >&2
  fi
  measure current target/release/px4-cas "$n"
  tail -n 1 "$runs" >&2
done
rm -f "$out/.run.json" "$out/.rss"
python3 - "$runs" > "$out/scale.md" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
base = {r["encounters"]: r for r in rows if r["binary"] == "baseline"}
print("| encounters | peak RSS, MiB | encounters/s | baseline peak RSS, MiB | baseline encounters/s | throughput ratio | same NMAC count |")
print("|---:|---:|---:|---:|---:|---:|---|")
for r in rows:
    if r["binary"] != "current": continue
    b = base.get(r["encounters"])
    cols = [f"{r['encounters']:,}", f"{r['peak_rss_mib']:.1f}", f"{r['encounters_per_s']:,.0f}"]
    if b:
        cols += [f"{b['peak_rss_mib']:.1f}", f"{b['encounters_per_s']:,.0f}",
                 f"{r['encounters_per_s'] / b['encounters_per_s']:.3f}",
                 "yes" if b["nmac_count"] == r["nmac_count"] else "NO"]
    else:
        cols += ["–"] * 4
    print("| " + " | ".join(cols) + " |")
PY
cat "$out/scale.md"
