#!/usr/bin/env bash
# The one test command (README and .ci/run both call it): formatting, lints, every test,
# the solver's must-show checks, the campaign's Slurm path, the independent pymavlink peer and
# the Debian package. Installs nothing it does not need: pymavlink (pinned) goes into .venv
# once, Debian's slurmctld/slurmd/munge (and dpkg-dev) packages once, cargo-deb (pinned) into
# target/tools once; otherwise offline except for those registries. The fuzz targets and
# cargo-deb build in the background (nice 19) while the tests run.
set -euo pipefail
cd "$(dirname "$0")/.."
# The tests need the release profile's speed, not its line tables (Cargo.toml keeps them for
# profiling and field backtraces): without them the test build takes about 14% less.
export CARGO_PROFILE_RELEASE_DEBUG=0
# Each step's header says when it started, in seconds since this script did.
step() { echo "== [${SECONDS} s] $*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy (all targets, -D warnings)"
cargo clippy --release --all-targets --locked -- -D warnings

step "cargo test (release: the solver tests run real solves): build"
mkdir -p target/background
cargo test --release --all-targets --locked --no-run --message-format=json-render-diagnostics \
    >target/background/test-build.json

# The fuzz targets and cargo-deb compile in the background at the lowest priority while the
# tests run: much of the tests' wall time is real-time flights that leave both cores idle.
# The steps that need them wait for them, and show their log if they failed.
nice -n 19 scripts/fuzz.sh build 5 >target/background/fuzz-build.log 2>&1 &
fuzz_build=$!
nice -n 19 scripts/deb-test.sh --tools-only >target/background/deb-tools.log 2>&1 &
deb_tools=$!
# On an early exit the background steps stop too, with every process they started.
kill_tree() { local c; for c in $(pgrep -P "$1"); do kill_tree "$c"; done; kill "$1" 2>/dev/null || true; }
trap 'kill_tree "$fuzz_build"; kill_tree "$deb_tools"; [ -z "${solver_run:-}" ] || kill_tree "$solver_run"; wait' EXIT
# await PID LOG WHAT: waits for a background step; its log and a failure if it failed.
await() {
    if ! wait "$1"; then
        cat "$2"
        echo "scripts/test.sh: $3 failed (log above, in $2)" >&2
        exit 1
    fi
}

# The CPU-bound solver tests (each solves for a minute or two) run beside the rest, whose
# flights are in real time and leave the cores idle; at nice 19 they do not delay a flight.
# Cargo holds its build lock while it runs tests, so they run as the suite's binary (one
# binary, tests/suite/main.rs), filtered to their modules, from the package root as cargo would.
solver_tests=(tiger_family default_policy)
suite=$(python3 -c 'import json, sys
for line in open(sys.argv[1]):
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "suite" and "test" in m["target"]["kind"] and m.get("executable"):
        print(m["executable"])' target/background/test-build.json)
[ -n "$suite" ] || { echo "scripts/test.sh: no test binary for tests/suite/main.rs" >&2; exit 1; }
solver_filters=()
other_filters=()
for t in "${solver_tests[@]}"; do
    # A filter that matches nothing would pass with "0 passed": the module must have tests.
    listed=$("$suite" --list "$t::" | grep -c ': test$' || true)
    [ "$listed" -gt 0 ] || { echo "scripts/test.sh: the suite binary has no tests in module $t (tests/suite/$t.rs, declared in tests/suite/main.rs)" >&2; exit 1; }
    solver_filters+=("$t::")
    other_filters+=(--skip "$t::")
done
(echo "     Running $suite ${solver_filters[*]}"; nice -n 19 "$suite" "${solver_filters[@]}" &&
    echo "     finished at ${SECONDS} s") \
    >target/background/solver-tests.log 2>&1 &
solver_run=$!

step "cargo test (release: the solver tests run real solves): run (all but ${solver_tests[*]})"
cargo test --release --locked --lib --bins --examples --benches
cargo test --release --locked --test '*' -- "${other_filters[@]}"

step "a campaign as a Slurm array job on a single-node Slurm cluster started here (installs slurm-wlm and munge)"
scripts/slurm/campaign-test.sh

step "Tiger family: every variant's solved graph against its exact optimum, with the default solver settings"
tiger=$(cargo run --release --locked --quiet --example tiger -- --family --json)
echo "$tiger"
python3 - "$tiger" <<'PY'
import json, sys
reports = json.loads(sys.argv[1])
# Each variant: ≥ 98% of the optimum, an upper bound above it up to the sampled model's error
# (1%, as tests/suite/tiger_family.rs allows; `wary` is 0.12% below), the gap within 25% of the
# value, and within 20 s (1–4 s on an idle 2-core machine, docs/solver.md; CI gets slack).
failed = 0
for r in reports:
    ok = (r["ratio"] >= 0.98 and r["upper_bound"] >= 0.99 * r["exact"]
          and r["upper_bound"] - r["lower_bound"] <= 0.25 * r["value"] and r["seconds"] <= 20.0 * 1.5)
    failed += not ok
    print("%s %s: value %.3f ± %.3f (exact %.3f, ratio %.4f), bounds [%.3f, %.3f], in %.1f s" % ("ok" if ok else "FAILED", r["name"], r["value"], r["ci95"], r["exact"], r["ratio"], r["lower_bound"], r["upper_bound"], r["seconds"]))
print("%d passed, %d failed: the Tiger family" % (len(reports) - failed, failed))
sys.exit(1 if failed or not reports else 0)
PY

step "independent pymavlink peer against the daemon (tests/peer/px4_peer.py)"
PYMAVLINK_VERSION=2.4.50
if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('pymavlink') != '$PYMAVLINK_VERSION')" 2>/dev/null; then
    python3 -m venv .venv
    .venv/bin/pip install --quiet "pymavlink==$PYMAVLINK_VERSION"
fi
cargo build --release --locked --quiet
.venv/bin/python tests/peer/px4_peer.py target/release/px4-cas .

# The solver tests ran beside everything above (most of it real-time flights and the
# peer's sessions, which leave the cores idle). The package build waits for them: cargo deb
# may rebuild target/release/px4-cas, which the re-solve test runs.
step "cargo test: ${solver_tests[*]}, run beside the steps above"
await "$solver_run" target/background/solver-tests.log "the solver tests (${solver_tests[*]})"
cat target/background/solver-tests.log

# Last of the background steps: the fuzz build (the longest) has had every step above to
# use the cores they left idle.
step "fuzzing: every cargo-fuzz target, briefly"
await "$fuzz_build" target/background/fuzz-build.log "building the fuzz targets"
scripts/fuzz.sh 5

step "the Debian package: cargo deb, its contents, control fields, config and unit in a scratch root, maintainer scripts with stubs (scripts/deb-test.sh; installs cargo-deb into target/tools once)"
await "$deb_tools" target/background/deb-tools.log "installing cargo-deb"
scripts/deb-test.sh
step "all passed"
