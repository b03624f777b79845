#!/usr/bin/env bash
# Runs every cargo-fuzz target for SECONDS each (default 5), seeded with the shipped
# policies and configs. scripts/test.sh runs it briefly; for a real campaign:
#   scripts/fuzz.sh 3600
# `scripts/fuzz.sh build [SECONDS]` only installs cargo-fuzz and builds the targets as a run
# of SECONDS would (scripts/test.sh does that in the background while the tests run).
# cargo-fuzz needs nightly compiler flags; RUSTC_BOOTSTRAP=1 lets the one stable toolchain
# accept them. Crashes are written to fuzz/artifacts/<target>/ and fail the run.
set -euo pipefail
cd "$(dirname "$0")/.."
build_only=false
[ "${1:-}" = build ] && { build_only=true; shift; }
seconds=${1:-5}
version=0.13.2
if [ "$(cargo fuzz --version 2>/dev/null)" != "cargo-fuzz $version" ]; then
  echo "installing cargo-fuzz $version"
  cargo install cargo-fuzz --locked --version "$version" --quiet
fi
export RUSTC_BOOTSTRAP=1
seed() { local dir="fuzz/corpus/$1"; shift; mkdir -p "$dir"; cp "$@" "$dir/"; }
seed policy_file policies/*.json
seed config_files config/*.toml
mkdir -p fuzz/corpus/daemon_messages fuzz/corpus/link_frames
# Short runs (the test suite's) build unoptimised, without AddressSanitizer and without
# debug info: compiling dominates a 5 s run (about 2 minutes on 2 cores instead of 3; the
# coverage-guided search is the same). Longer runs build optimised, with AddressSanitizer.
flags=(-O)
if [ "$seconds" -le 60 ]; then
  flags=(--dev -s none)
  export CARGO_PROFILE_DEV_DEBUG=0
fi
cd fuzz
cargo fuzz build "${flags[@]}"
$build_only && exit 0
for target in $(cargo fuzz list); do
  echo "== fuzz $target for ${seconds} s"
  cargo fuzz run "${flags[@]}" "$target" "corpus/$target" -- -max_total_time="$seconds" 2>&1 | tail -n 1
done
