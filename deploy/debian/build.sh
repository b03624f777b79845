#!/usr/bin/env bash
# Builds the Debian package target/debian/px4-cas_<version>-1_<arch>.deb: generates the
# installed configuration and unit (deploy/debian/generate.sh) where Cargo.toml's
# [package.metadata.deb] assets expect them, runs `cargo deb --locked --strip`, and removes
# the generated files again, so that a later plain `cargo deb` fails instead of packaging
# stale copies.
# Usage: deploy/debian/build.sh [cargo deb options], e.g. --target aarch64-unknown-linux-gnu.
# --strip is added unless --no-strip, --separate-debug-symbols or --dbgsym is given (the
# release profile keeps line tables, `debug = 1`, which cargo-deb would otherwise ship).
# cargo deb's output goes to stderr; stdout is the path of each .deb made.
set -euo pipefail
cd "$(dirname "$0")/../.."
prog=deploy/debian/build.sh
die() { echo "$prog: $*" >&2; exit 1; }

cargo deb --version >/dev/null 2>&1 \
    || die "cargo-deb is not installed: cargo install --locked cargo-deb (scripts/deb-test.sh installs a pinned one under target/tools)"

target_dir=$(cargo metadata --format-version 1 --no-deps --locked \
    | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')
[ -n "$target_dir" ] || die "cannot find the Cargo target directory (cargo metadata)"

# Where cargo deb resolves the assets' target/release/ prefix: the target directory, the
# target triple when cross-compiling, the profile.
triples=() profile=release strip=(--strip) locked=(--locked)
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    case ${args[i]} in
        --) break ;;
        --target) triples+=("${args[i + 1]:-}"); i=$((i + 1)) ;;
        --target=*) triples+=("${args[i]#--target=}") ;;
        --profile) profile=${args[i + 1]:-}; i=$((i + 1)) ;;
        --profile=*) profile=${args[i]#--profile=} ;;
        --strip | --no-strip | --separate-debug-symbols | --dbgsym) strip=() ;;
        --locked | --frozen | --offline) locked=() ;;
    esac
done
if [ ${#triples[@]} -eq 0 ] && [ -n "${CARGO_BUILD_TARGET:-}" ]; then triples=("$CARGO_BUILD_TARGET"); fi
dirs=()
if [ ${#triples[@]} -eq 0 ]; then
    dirs=("$target_dir/$profile/debian-assets")
else
    for t in "${triples[@]}"; do dirs+=("$target_dir/$t/$profile/debian-assets"); done
fi

trap 'rm -rf "${dirs[@]}"' EXIT
deploy/debian/generate.sh "${dirs[0]}"
for d in "${dirs[@]:1}"; do mkdir -p "$d" && cp -p "${dirs[0]}"/* "$d"/; done

cargo deb "${locked[@]}" "${strip[@]}" "$@"
