#!/usr/bin/env bash
# The one test command (README and .ci/run both call it): formatting, lints, every test,
# the solver's must-show checks and the independent pymavlink peer. Installs nothing it does
# not need: pymavlink (pinned) goes into .venv once; otherwise offline except for the crates
# registry.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy (all targets, -D warnings)"
cargo clippy --release --all-targets --locked -- -D warnings

echo "== cargo test (release: the solver tests run real solves)"
cargo test --release --all-targets --locked

echo "== fuzzing: every cargo-fuzz target, briefly"
scripts/fuzz.sh 5

echo "== Tiger: value of the solved graph by independent simulation, against the exact optimum"
tiger=$(cargo run --release --locked --quiet --example tiger -- --json)
echo "$tiger"
python3 - "$tiger" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
ok = r["value"] >= 19.0 and r["seconds"] <= 10.0 * 3  # 10 s on an idle machine; CI gets slack
# "exact" (the optimum, ≈ 19.37) and "ratio" (value / exact) are reported, not yet checked.
print(("1 passed, 0 failed" if ok else "0 passed, 1 failed") + ": tiger value %.3f ± %.3f in %.1f s; exact optimum %.3f, ratio %.4f" % (r["value"], r["ci95"], r["seconds"], r["exact"], r["ratio"]))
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
