#!/usr/bin/env bash
# The Debian package, built and checked without touching this system (scripts/test.sh runs
# it): deploy/debian/build.sh makes target/debian/px4-cas_<version>-1_<arch>.deb, and this
#  - checks that deploy/debian/generate.sh fails on a config or unit it cannot substitute;
#  - lists it (dpkg-deb -c): exactly the expected files, owned by root, with their modes;
#  - reads its control fields (dpkg-deb -f) and control members (conffiles, scripts);
#  - unpacks it into a scratch root (dpkg-deb -x, no dpkg database) and checks there the
#    installed config (the shipped one but for three keys, read with Python's tomllib; then
#    `px4-cas config check` by the packaged binary on a copy whose /usr/share/px4-cas and
#    /var/log/px4-cas paths point into the scratch root), the shipped policies and models
#    (identical to the repository's), the unit (`systemd-analyze verify --root` on the
#    scratch root with this machine's systemd units copied in; `systemd-analyze security`
#    as tests/suite/service.rs) and the stripped binary;
#  - runs postinst/prerm/postrm with adduser, addgroup, getent, systemctl, deb-systemd-invoke
#    and the user-deleting commands replaced by stubs on PATH that record their arguments:
#    the user is created once (idempotent), nothing is enabled, started or deleted.
# Installs what it needs: Debian's dpkg-dev (dpkg-shlibdeps, for cargo-deb's Depends) and
# systemd (systemd-analyze) with apt-get if missing (root), and cargo-deb (pinned) with
# `cargo install --locked` into target/tools unless that version is already on PATH.
# Fails with a message if it cannot. Prints "N passed, M failed" and the times.
# Usage: scripts/deb-test.sh [--tools-only]
set -euo pipefail
cd "$(dirname "$0")/.."
started=$(date +%s.%N)
CARGO_DEB_VERSION=3.8.0
prog=scripts/deb-test.sh
die() { echo "$prog: $*" >&2; exit 1; }
passed=0 failed=0
ok() { echo "ok: $*"; passed=$((passed + 1)); }
bad() { echo "FAIL: $*" >&2; failed=$((failed + 1)); }
# check DESCRIPTION COMMAND...: one check.
check() { local what=$1; shift; if "$@"; then ok "$what"; else bad "$what"; fi; }
fails() { ! "$@"; }
elapsed() { python3 -c "import sys; print(round(float(sys.argv[2]) - float(sys.argv[1]), 1))" "$1" "$(date +%s.%N)"; }

# --- tools ----------------------------------------------------------------------------
missing=()
command -v dpkg-deb >/dev/null || die "dpkg-deb not found: this test expects Debian or Ubuntu"
command -v dpkg-shlibdeps >/dev/null || missing+=(dpkg-dev)
command -v systemd-analyze >/dev/null || missing+=(systemd)
command -v python3 >/dev/null || die "python3 not found"
if ((${#missing[@]})); then
    [ "$(id -u)" = 0 ] || die "missing ${missing[*]} (apt-get install ${missing[*]}): run as root or install them"
    echo "== installing ${missing[*]} with apt-get"
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}" >/dev/null 2>&1 \
        || { DEBIAN_FRONTEND=noninteractive apt-get update >/dev/null 2>&1 &&
             DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}" >/dev/null; } \
        || die "apt-get could not install ${missing[*]}"
fi

metadata=$(cargo metadata --format-version 1 --no-deps --locked)
target_dir=$(python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])' <<<"$metadata")
tools=$target_dir/tools
install_s=0
if [ "$(cargo deb --version 2>/dev/null)" != "cargo-deb $CARGO_DEB_VERSION" ]; then
    export PATH=$tools/bin:$PATH
    if [ "$(cargo deb --version 2>/dev/null)" != "cargo-deb $CARGO_DEB_VERSION" ]; then
        echo "== installing cargo-deb $CARGO_DEB_VERSION into $tools (cargo install --debug --locked; under a minute on 2 cores)"
        t=$(date +%s.%N)
        # Its own temporary build directory: nothing of it lands in the project's target.
        # Unoptimised (--debug): half the compile time (42 s against 81 s on 2 cores), and
        # it builds the package as fast (about 7 s either way).
        env -u CARGO_TARGET_DIR cargo install --debug --locked --quiet --root "$tools" cargo-deb --version "$CARGO_DEB_VERSION" \
            || die "could not install cargo-deb $CARGO_DEB_VERSION (cargo install --locked --root $tools cargo-deb); crates.io must be reachable"
        install_s=$(elapsed "$t")
        [ "$(cargo deb --version 2>/dev/null)" = "cargo-deb $CARGO_DEB_VERSION" ] \
            || die "installed cargo-deb $CARGO_DEB_VERSION into $tools, but \`cargo deb\` runs $(cargo deb --version 2>&1)"
    fi
fi

# `--tools-only`: stop here, with the tools installed (scripts/test.sh installs them in the
# background while the tests run).
[ "${1:-}" = --tools-only ] && { echo "tools ready: $(cargo deb --version)"; exit 0; }

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# --- the generator refuses what it cannot substitute ------------------------------------
gen_fails() { # gen_fails WHAT EXPECTED_MESSAGE_PART CONFIG UNIT
    local out
    if out=$(PX4_CAS_DEB_CONFIG=$3 PX4_CAS_DEB_UNIT=$4 deploy/debian/generate.sh "$tmp/gen-$1" 2>&1); then
        bad "generate.sh accepts a config/unit with $1"
    elif grep -qF -- "$2" <<<"$out"; then
        ok "generate.sh fails on $1: $(head -n 1 <<<"$out")"
    else
        bad "generate.sh fails on $1 but does not say \"$2\": $out"
    fi
}
config=$PWD/config/px4-cas.toml unit=$PWD/systemd/px4-cas.service
grep -v '^model = ' "$config" >"$tmp/no-model.toml"
gen_fails "no [policy] model" "[policy] model: found 0 times" "$tmp/no-model.toml" "$unit"
sed 's/^\[recorder\]$/[recorder]\npath = "x.jsonl"/' "$config" >"$tmp/two-paths.toml"
gen_fails "[recorder] path twice" "[recorder] path: found 2 times" "$tmp/two-paths.toml" "$unit"
sed 's|^file = "policies/\([^"]*\)"|file = "elsewhere/\1"|' "$config" >"$tmp/unshipped.toml"
gen_fails "an unshipped policy" "is not shipped by the package" "$tmp/unshipped.toml" "$unit"
sed 's|^ExecStart=\(.*\)$|ExecStart=\1 --verbose|' "$unit" >"$tmp/exec.service"
gen_fails "other ExecStart arguments" "expected '<px4-cas> run --config /etc/px4-cas/px4-cas.toml'" "$config" "$tmp/exec.service"
grep -v '^LogsDirectory=' "$unit" >"$tmp/nologs.service"
gen_fails "no LogsDirectory=" "expected exactly one LogsDirectory= line" "$config" "$tmp/nologs.service"

# --- build ----------------------------------------------------------------------------
echo "== deploy/debian/build.sh (cargo deb $CARGO_DEB_VERSION)"
t=$(date +%s.%N)
deploy/debian/build.sh >"$tmp/build.out" 2>"$tmp/build.err" || { cat "$tmp/build.err" >&2; die "deploy/debian/build.sh failed"; }
build_s=$(elapsed "$t")
deb=$(tail -n 1 "$tmp/build.out")
[ -f "$deb" ] || { cat "$tmp/build.out" "$tmp/build.err" >&2; die "no .deb: build.sh printed '$deb'"; }
echo "   $deb ($(du -k "$deb" | cut -f1) KiB) in ${build_s} s"
grep -i 'warning' "$tmp/build.err" | sed 's/^/   cargo deb: /' || true
check "build.sh removes the generated files (a later plain cargo deb cannot package stale ones)" \
    test ! -e "$target_dir/release/debian-assets"

# --- contents: dpkg-deb -c ------------------------------------------------------------
expected=$tmp/expected
{
    echo "-rwxr-xr-x ./usr/bin/px4-cas"
    echo "-rw-r--r-- ./etc/px4-cas/px4-cas.toml"
    echo "-rw-r--r-- ./lib/systemd/system/px4-cas.service"
    for f in policies/*.json config/model*.toml; do echo "-rw-r--r-- ./usr/share/px4-cas/$f"; done
    for f in README.md docs/*.md; do echo "-rw-r--r-- ./usr/share/doc/px4-cas/${f#docs/}"; done
    echo "-rw-r--r-- ./usr/share/doc/px4-cas/copyright"
} | sort >"$expected"
dpkg-deb -c "$deb" >"$tmp/listing"
awk '$1 !~ /^d/ { print $1, $6 }' "$tmp/listing" | sort >"$tmp/files"
if diff -u "$expected" "$tmp/files" >"$tmp/files.diff"; then
    ok "dpkg-deb -c: the $(wc -l <"$expected") expected files with their modes, nothing else (binary 0755, config and unit 0644)"
else
    bad "dpkg-deb -c differs from the expected files and modes (- expected, + packaged):"; cat "$tmp/files.diff" >&2
fi
check "dpkg-deb -c: every entry is owned by root/root (0/0)" \
    test -z "$(awk '$2 != "0/0" && $2 != "root/root"' "$tmp/listing")"
check "dpkg-deb -c: directories are 0755" test -z "$(awk '$1 ~ /^d/ && $1 != "drwxr-xr-x"' "$tmp/listing")"

# --- control: dpkg-deb -f, -e ---------------------------------------------------------
field() { dpkg-deb -f "$deb" "$1"; }
cargo_field() { python3 -c 'import json, sys; p = json.load(sys.stdin)["packages"][0]; print(eval(sys.argv[1]))' "$1" <<<"$metadata"; }
version=$(cargo_field 'p["version"]')
check "Package: px4-cas" test "$(field Package)" = px4-cas
check "Version: $version-1 (Cargo.toml's version, cargo-deb's revision 1)" test "$(field Version)" = "$version-1"
arch=$(dpkg --print-architecture)
check "Architecture: $arch (this machine's)" test "$(field Architecture)" = "$arch"
[ "$(uname -m)" != x86_64 ] || check "Architecture: amd64 on x86_64" test "$(field Architecture)" = amd64
check "Maintainer: as in [package.metadata.deb]" test "$(field Maintainer)" = "$(cargo_field 'p["metadata"]["deb"]["maintainer"]')"
check "Section misc, Priority optional" test "$(field Section) $(field Priority)" = "misc optional"
mkdir "$tmp/control"
dpkg-deb -e "$deb" "$tmp/control"
# The description: Cargo.toml's description (cargo-deb wraps it at 79 characters), then
# [package.metadata.deb] extended-description.
if python3 - "$tmp/control/control" "$metadata" <<'PY'
import json, re, sys
control = open(sys.argv[1]).read()
p = json.loads(sys.argv[2])["packages"][0]
m = re.search(r"^Description: (.*(?:\n .*)*)", control, re.M)
text = " ".join(l.strip() for l in m.group(1).split("\n"))
want = " ".join((p["description"] + " " + p["metadata"]["deb"]["extended-description"]).split())
if text != want:
    sys.exit(f"Description is\n  {text}\nexpected\n  {want}")
if len(p["description"]) > 79:
    print(f"note: Cargo.toml's description is {len(p['description'])} characters: cargo-deb wraps it, "
          "so the synopsis shown by apt is its first 79-character line")
PY
then ok "Description: Cargo.toml's description, then extended-description"; else bad "Description"; fi
# Depends: what dpkg-shlibdeps says of the packaged binary (cargo-deb's $auto, libgcc left
# out as cargo-deb does), and adduser for postinst.
mkdir -p "$tmp/root" "$tmp/shlibdeps/debian"
dpkg-deb -x "$deb" "$tmp/root"
root=$tmp/root
touch "$tmp/shlibdeps/debian/control"
shlibs=$(cd "$tmp/shlibdeps" && dpkg-shlibdeps -O "$root/usr/bin/px4-cas" 2>/dev/null | sed -n 's/^shlibs:Depends=//p')
want_depends=$( { echo adduser; tr ',' '\n' <<<"$shlibs" | sed 's/^ *//; s/ *$//' | grep -v -e '^libgcc-' -e '^libgcc1' -e '^$'; } | sort -u | paste -sd, | sed 's/,/, /g')
depends=$(field Depends)
check "Depends: $depends (= adduser + dpkg-shlibdeps of the packaged binary: $shlibs)" \
    test "$(tr ',' '\n' <<<"$depends" | sed 's/^ *//' | sort | paste -sd, | sed 's/,/, /g')" = "$want_depends"
check "Depends includes libc6 (>= …)" grep -qE '(^|, )libc6 \(>= [0-9.]+\)' <<<"$depends"
check "conffiles: exactly /etc/px4-cas/px4-cas.toml" test "$(cat "$tmp/control/conffiles")" = /etc/px4-cas/px4-cas.toml
for s in postinst prerm postrm; do
    check "control $s: 0755 and identical to deploy/debian/maintainer-scripts/$s" \
        sh -c '[ "$(stat -c %a "$1")" = 755 ] && cmp -s "$1" "$2"' _ "$tmp/control/$s" "deploy/debian/maintainer-scripts/$s"
done
check "control: no preinst" test ! -e "$tmp/control/preinst"

# --- unpacked into a scratch root -----------------------------------------------------
installed=$root/etc/px4-cas/px4-cas.toml
logs_dir=$(sed -n 's/^LogsDirectory=//p' systemd/px4-cas.service)
if python3 - "$installed" config/px4-cas.toml "$root" "$logs_dir" <<'PY'
import os, sys, tomllib
installed, shipped = (tomllib.load(open(p, "rb")) for p in sys.argv[1:3])
root, logs = sys.argv[3], sys.argv[4]
want = dict(shipped)
want["policy"] = dict(shipped["policy"], file="/usr/share/px4-cas/" + shipped["policy"]["file"],
                      model="/usr/share/px4-cas/" + shipped["policy"]["model"])
want["recorder"] = dict(shipped["recorder"], path=f"/var/log/{logs}/flight.jsonl")
if installed != want:
    diff = {k: (installed.get(k), want.get(k)) for k in set(installed) | set(want) if installed.get(k) != want.get(k)}
    sys.exit(f"installed config differs from the expected one: {diff}")
for key in ("file", "model"):
    path = installed["policy"][key]
    if not os.path.isfile(root + path):
        sys.exit(f"[policy] {key} = {path}: not in the package")
print(f"   [policy] file = {installed['policy']['file']}, model = {installed['policy']['model']}, "
      f"[recorder] path = {installed['recorder']['path']}")
PY
then ok "installed config = config/px4-cas.toml except [policy] file, model -> /usr/share/px4-cas/…, [recorder] path -> /var/log/$logs_dir/flight.jsonl; those files are in the package"; else bad "installed config"; fi
same=1
for f in policies/*.json config/model*.toml; do cmp -s "$f" "$root/usr/share/px4-cas/$f" || { same=0; echo "differs: $f" >&2; }; done
check "usr/share/px4-cas: the policies and models are the repository's, byte for byte" test $same = 1
# The packaged binary checks the installed config with its paths pointed into the scratch
# root (the config's /usr/share/px4-cas do not exist on this machine): every key parsed,
# the policy loaded and compared with its model.
mkdir -p "$tmp/log"
sed -e "s|\"/usr/share/px4-cas/|\"$root/usr/share/px4-cas/|g" -e "s|\"/var/log/$logs_dir/|\"$tmp/log/|g" \
    "$installed" >"$tmp/check.toml"
if "$root/usr/bin/px4-cas" config check --json "$tmp/check.toml" >"$tmp/check.json" 2>"$tmp/check.err"; then
    if python3 - "$tmp/check.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"   {r['mode']} mode, policy {r['nodes']} nodes, model_checked {r['model_checked']}, warnings {r['warnings']}")
sys.exit(0 if r["ok"] and r["model_checked"] and r["model_mismatch"] is None else 1)
PY
    then ok "px4-cas config check (the packaged binary) accepts the installed config: policy loaded, model compared, no mismatch"
    else bad "px4-cas config check result"; fi
else
    bad "px4-cas config check on the installed config: $(cat "$tmp/check.err")"
fi
# No symbol table either: scripts/test.sh builds without line tables, so only the symbols
# tell a stripped binary from an unstripped one there.
check "usr/bin/px4-cas: stripped (no .symtab, no .debug_info), runs (--version)" \
    sh -c '! readelf -S "$1" | grep -qE "\.(symtab|debug_info)" && "$1" --version >/dev/null' _ "$root/usr/bin/px4-cas"

packaged_unit=$root/lib/systemd/system/px4-cas.service
check "unit: ExecStart=/usr/bin/px4-cas run --config /etc/px4-cas/px4-cas.toml" \
    test "$(grep '^ExecStart=' "$packaged_unit")" = "ExecStart=/usr/bin/px4-cas run --config /etc/px4-cas/px4-cas.toml"
check "unit: the repository's but for ExecStart= and a comment on top" \
    test "$(diff systemd/px4-cas.service "$packaged_unit" | grep -c '^[<>]')" = 3
doc=$(sed -n 's|^Documentation=file:||p' "$packaged_unit")
check "unit: Documentation=file:$doc is in the package" test -f "$root$doc"
# systemd-analyze verify with the scratch root as / (so ExecStart's /usr/bin/px4-cas is the
# packaged one), this machine's own units (targets, sysinit) copied in; any message fails.
mkdir -p "$root/usr/lib/systemd"
cp -a /usr/lib/systemd/system "$root/usr/lib/systemd/"
rm -f "$root/usr/lib/systemd/system/px4-cas.service" # one installed here is not the one tested
if out=$(systemd-analyze verify --root="$root" /lib/systemd/system/px4-cas.service 2>&1) && [ -z "$out" ]; then
    ok "systemd-analyze verify --root=<scratch root> /lib/systemd/system/px4-cas.service: no message"
else
    bad "systemd-analyze verify: $out"
fi
score=$(systemd-analyze security --offline=true --no-pager "$packaged_unit" 2>/dev/null | sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p')
check "systemd-analyze security: the packaged unit's exposure ${score:-?} <= 2.0 (as tests/suite/service.rs)" \
    python3 -c 'import sys; sys.exit(not (sys.argv[1] and float(sys.argv[1]) <= 2.0))' "${score:-}"

# --- maintainer scripts, with stubs ---------------------------------------------------
ctl=$tmp/control
for s in postinst prerm postrm; do
    check "$s: sh -n and dash -n" sh -c 'sh -n "$1" && { ! command -v dash >/dev/null || dash -n "$1"; }' _ "$ctl/$s"
done
stubbed="adduser addgroup useradd groupadd deluser delgroup userdel groupdel usermod getent systemctl deb-systemd-invoke"
check "maintainer scripts call the stubbed commands by name only (no absolute paths)" \
    sh -c '! grep -nE "/(usr/)?s?bin/($(echo $1 | tr " " "|"))\b" "$2"/postinst "$2"/prerm "$2"/postrm' _ "$stubbed" "$ctl"
stubs=$tmp/stubs
mkdir -p "$stubs"
cat >"$stubs/stub" <<'EOF'
#!/bin/sh
# Records "NAME ARGS" in $STUB_STATE/calls; keeps users and groups in $STUB_STATE/passwd,
# $STUB_STATE/group; `systemctl is-active` is true while $STUB_STATE/active exists.
name=$(basename "$0")
echo "$name $*" >>"$STUB_STATE/calls"
for last; do :; done
case $name in
getent) touch "$STUB_STATE/$1"; grep -qx "$2" "$STUB_STATE/$1" && echo "$2:x:999:999::/var/lib/$2:/usr/sbin/nologin" ;;
adduser) echo "$last" >>"$STUB_STATE/passwd" ;;
addgroup) echo "$last" >>"$STUB_STATE/group" ;;
systemctl) case " $* " in *" is-active "*) [ -e "$STUB_STATE/active" ] ;; esac ;;
esac
EOF
chmod +x "$stubs/stub"
for c in $stubbed; do ln -s stub "$stubs/$c"; done
# The same scripts, with systemd "running": /run/systemd/system pointed at a scratch dir.
mkdir -p "$tmp/run-systemd" "$tmp/sd"
for s in postinst prerm postrm; do sed "s|/run/systemd/system|$tmp/run-systemd|g" "$ctl/$s" >"$tmp/sd/$s"; done
state=$tmp/state
# run SCRIPT ARGS...: the script under sh with the stubs first on PATH; fresh call log.
run() {
    : >"$state/calls"
    PATH="$stubs:$PATH" STUB_STATE=$state DPKG_ROOT=${fake_root:-} sh "$@" >"$tmp/out" 2>&1
}
calls() { cat "$state/calls"; }
calls_of() { grep -E "^($(tr ' ' '|' <<<"$1")) " "$state/calls" || true; }
user=$(sed -n 's/^User=//p' "$packaged_unit") group=$(sed -n 's/^Group=//p' "$packaged_unit")
add_group="addgroup --quiet --system $group"
add_user="adduser --quiet --system --ingroup $group --no-create-home --home /var/lib/px4-cas --shell /usr/sbin/nologin $user"
deleters="deluser delgroup userdel groupdel usermod useradd groupadd"

rm -rf "$state"; mkdir -p "$state"
check "postinst configure (first install): exit 0" run "$ctl/postinst" configure ""
check "postinst creates the unit's User=$user and Group=$group: addgroup --system, adduser --system --no-create-home" \
    test "$(calls_of "adduser addgroup")" = "$add_group"$'\n'"$add_user"
check "postinst: the user and group exist afterwards (as the stubs' getent sees them)" \
    sh -c 'grep -qx "$1" "$3/passwd" && grep -qx "$2" "$3/group"' _ "$user" "$group" "$state"
check "postinst without systemd: no systemctl" test -z "$(calls_of "systemctl deb-systemd-invoke")"
if command -v adduser >/dev/null; then
    help=$(adduser --help 2>&1 || true)
    flags_ok=1
    for f in $(grep -oE -- '--[a-z-]+' <<<"$add_group $add_user" | sort -u); do
        grep -qE -- "(^|[[ ])$f([] ]|$)" <<<"$help" || { flags_ok=0; echo "adduser --help has no $f" >&2; }
    done
    check "postinst: every adduser/addgroup option it uses is in this machine's adduser --help" test $flags_ok = 1
fi
check "postinst configure again (reinstall): exit 0" run "$ctl/postinst" configure "$version-1"
check "postinst is idempotent: an existing user and group are not created again" test -z "$(calls_of "adduser addgroup")"
rm -rf "$state"; mkdir -p "$state"; echo "$group" >"$state/group"
run "$ctl/postinst" configure ""
check "postinst with the group already there (e.g. made by the operator): only adduser --ingroup" \
    test "$(calls_of "adduser addgroup")" = "$add_user"
check "postinst never deletes or changes accounts" test -z "$(calls_of "$deleters")"

rm -rf "$state"; mkdir -p "$state"
run "$tmp/sd/postinst" configure ""
check "postinst with systemd: daemon-reload only (not enabled, not started)" \
    test "$(calls_of "systemctl deb-systemd-invoke")" = "systemctl --system daemon-reload"
touch "$state/active"
run "$tmp/sd/postinst" configure "$version-1"
check "postinst on upgrade with the service running: no restart, says to restart it on the ground" \
    sh -c '! grep -Eq "(restart|stop|start|enable) " "$1/calls" && grep -q "restart it on the ground" "$2"' _ "$state" "$tmp/out"
run "$tmp/sd/prerm" remove
check "prerm remove with systemd: stops the service" test "$(calls)" = "deb-systemd-invoke stop px4-cas.service"
run "$tmp/sd/prerm" upgrade "$version-2"
check "prerm upgrade: leaves the service alone" test -z "$(calls)"
run "$ctl/prerm" remove
check "prerm remove without systemd: nothing" test -z "$(calls)"
run "$tmp/sd/postrm" remove
check "postrm remove: daemon-reload, the user and group kept" \
    test "$(calls)" = "systemctl --system daemon-reload"
# Purge in a fake root (postrm honours DPKG_ROOT): the enable link goes; the operator's key,
# drop-in and flight logs stay; the user stays.
fake_root=$tmp/fake-root
mkdir -p "$fake_root/etc/systemd/system/multi-user.target.wants" "$fake_root/etc/systemd/system/px4-cas.service.d" \
    "$fake_root/etc/px4-cas" "$fake_root/var/log/px4-cas"
ln -s /lib/systemd/system/px4-cas.service "$fake_root/etc/systemd/system/multi-user.target.wants/px4-cas.service"
touch "$fake_root/etc/px4-cas/mavlink-key" "$fake_root/etc/systemd/system/px4-cas.service.d/override.conf" \
    "$fake_root/var/log/px4-cas/flight.jsonl"
check "postrm purge: exit 0" run "$tmp/sd/postrm" purge
check "postrm purge: the systemctl-enable link to the removed unit is gone" \
    test ! -L "$fake_root/etc/systemd/system/multi-user.target.wants/px4-cas.service"
check "postrm purge: the operator's key, drop-in and flight logs are kept" \
    test -e "$fake_root/etc/px4-cas/mavlink-key" -a -e "$fake_root/etc/systemd/system/px4-cas.service.d/override.conf" \
    -a -e "$fake_root/var/log/px4-cas/flight.jsonl"
check "postrm purge: the user and group are kept (no deluser/delgroup)" \
    test "$(calls)" = "systemctl --system daemon-reload"
fake_root=
for s in postinst prerm postrm; do
    check "$s with an unknown argument: exit non-zero" fails run "$ctl/$s" bogus
done

echo "$passed passed, $failed failed: scripts/deb-test.sh ($deb) in $(elapsed "$started") s (cargo-deb install ${install_s} s, package build ${build_s} s)"
[ "$failed" = 0 ]
