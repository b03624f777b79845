#!/usr/bin/env bash
# The one test command (README and .ci/run both call it): formatting, lints, every test,
# the solver's must-show checks, the campaign's Slurm path, the independent pymavlink peer and
# the Debian package. Installs nothing it does not need: pymavlink (pinned) goes into .venv
# once, Debian's slurmctld/slurmd/munge (and dpkg-dev) packages once, cargo-deb (pinned) into
# target/tools once; otherwise offline except for those registries. The fuzz targets and
# cargo-deb build in the background (nice 19) while the tests run.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy (all targets, -D warnings)"
cargo clippy --release --all-targets --locked -- -D warnings

echo "== cargo test (release: the solver tests run real solves): build"
cargo test --release --all-targets --locked --no-run

# The fuzz targets and cargo-deb compile in the background at the lowest priority while the
# tests run: much of the tests' wall time is real-time flights that leave both cores idle.
# The steps that need them wait for them, and show their log if they failed.
mkdir -p target/background
nice -n 19 scripts/fuzz.sh build 5 >target/background/fuzz-build.log 2>&1 &
fuzz_build=$!
nice -n 19 scripts/deb-test.sh --tools-only >target/background/deb-tools.log 2>&1 &
deb_tools=$!
# On an early exit the background steps stop too, with every process they started.
kill_tree() { local c; for c in $(pgrep -P "$1"); do kill_tree "$c"; done; kill "$1" 2>/dev/null || true; }
trap 'kill_tree "$fuzz_build"; kill_tree "$deb_tools"; wait' EXIT
# await PID LOG WHAT: waits for a background step; its log and a failure if it failed.
await() {
    if ! wait "$1"; then
        cat "$2"
        echo "scripts/test.sh: $3 failed (log above, in $2)" >&2
        exit 1
    fi
}

echo "== cargo test (release: the solver tests run real solves): run"
cargo test --release --all-targets --locked

echo "== a campaign as a Slurm array job on a single-node Slurm cluster started here (installs slurm-wlm and munge)"
scripts/slurm/campaign-test.sh

echo "== fuzzing: every cargo-fuzz target, briefly"
await "$fuzz_build" target/background/fuzz-build.log "building the fuzz targets"
scripts/fuzz.sh 5

echo "== Tiger: the solved graph against the exact optimum, with the default solver settings"
tiger=$(cargo run --release --locked --quiet --example tiger -- --json)
echo "$tiger"
python3 - "$tiger" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
# ≥ 98% of the optimum, an upper bound above it, and well within 20 s (8 s on an idle
# 2-core machine; CI gets slack).
ok = r["ratio"] >= 0.98 and r["upper_bound"] >= r["exact"] and r["seconds"] <= 20.0 * 1.5
print(("1 passed, 0 failed" if ok else "0 passed, 1 failed") + ": tiger value %.3f ± %.3f (exact %.3f, ratio %.4f), bounds [%.3f, %.3f], in %.1f s" % (r["value"], r["ci95"], r["exact"], r["ratio"], r["lower_bound"], r["upper_bound"], r["seconds"]))
sys.exit(0 if ok else 1)
PY

echo "== independent pymavlink peer against the daemon (tests/peer/px4_peer.py)"
PYMAVLINK_VERSION=2.4.50
if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('pymavlink') != '$PYMAVLINK_VERSION')" 2>/dev/null; then
    python3 -m venv .venv
    .venv/bin/pip install --quiet "pymavlink==$PYMAVLINK_VERSION"
fi
cargo build --release --locked --quiet
.venv/bin/python tests/peer/px4_peer.py target/release/px4-cas .

echo "== the Debian package: cargo deb, its contents, control fields, config and unit in a scratch root, maintainer scripts with stubs (scripts/deb-test.sh; installs cargo-deb into target/tools once)"
await "$deb_tools" target/background/deb-tools.log "installing cargo-deb"
scripts/deb-test.sh
