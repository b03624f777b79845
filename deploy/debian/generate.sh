#!/usr/bin/env bash
# The installed configuration and unit of the Debian package, made from the shipped files
# at package-build time (deploy/debian/build.sh runs it), so that they cannot drift:
#
#   config/px4-cas.toml     -> OUT/px4-cas.toml      (/etc/px4-cas/px4-cas.toml)
#     [policy] file, [policy] model: a path relative to the repository becomes the same
#       path under /usr/share/px4-cas/, where the package puts policies/*.json and
#       config/model*.toml ("" stays "": no model to compare);
#     [recorder] path: /var/log/<the unit's LogsDirectory=>/flight.jsonl.
#   systemd/px4-cas.service -> OUT/px4-cas.service   (/lib/systemd/system/px4-cas.service)
#     ExecStart=: the executable becomes /usr/bin/px4-cas; its arguments must be exactly
#       "run --config /etc/px4-cas/px4-cas.toml".
#
# Nothing else changes but one comment line on top saying where the file comes from. A key
# that is missing, present more than once in its table, or not a plain "..." string is an
# error, and so is a path outside what the package ships: the script exits non-zero.
# Usage: deploy/debian/generate.sh OUT_DIR
# (PX4_CAS_DEB_CONFIG and PX4_CAS_DEB_UNIT name other input files: for its own test.)
set -euo pipefail
cd "$(dirname "$0")/../.."
prog=deploy/debian/generate.sh
die() { echo "$prog: $*" >&2; exit 1; }
[ $# -eq 1 ] || die "usage: $prog OUT_DIR"
out=$1
config=${PX4_CAS_DEB_CONFIG:-config/px4-cas.toml}
unit=${PX4_CAS_DEB_UNIT:-systemd/px4-cas.service}
share=/usr/share/px4-cas
conffile=/etc/px4-cas/px4-cas.toml
bin=/usr/bin/px4-cas

# toml_get FILE TABLE KEY: the value of the one `KEY = "..."` line of [TABLE].
toml_get() {
    awk -v table="$2" -v key="$3" '
        /^[[:space:]]*\[\[/ { section = "[[array]]"; next }
        /^[[:space:]]*\[/ { s = $0; sub(/^[[:space:]]*\[[[:space:]]*/, "", s); sub(/[[:space:]]*\].*$/, "", s); section = s; next }
        section == table && $0 ~ "^[[:space:]]*" key "[[:space:]]*=" {
            n++
            v = $0; sub(/^[^=]*=[[:space:]]*/, "", v)
            if (v !~ /^"[^"\\]*"([[:space:]]*(#.*)?)?$/) { bad = 1; next }
            sub(/^"/, "", v); sub(/".*$/, "", v); value = v
        }
        END {
            if (n != 1) { printf "[%s] %s: found %d times, expected once\n", table, key, n > "/dev/stderr"; exit 3 }
            if (bad) { printf "[%s] %s: not a plain \"...\" string\n", table, key > "/dev/stderr"; exit 3 }
            print value
        }' "$1"
}

# toml_set FILE TABLE KEY VALUE: FILE with that line's string replaced by VALUE (on stdout).
toml_set() {
    awk -v table="$2" -v key="$3" -v value="$4" '
        /^[[:space:]]*\[\[/ { section = "[[array]]" }
        /^[[:space:]]*\[[^[]/ { s = $0; sub(/^[[:space:]]*\[[[:space:]]*/, "", s); sub(/[[:space:]]*\].*$/, "", s); section = s }
        section == table && $0 ~ "^[[:space:]]*" key "[[:space:]]*=" {
            n++
            i = index($0, "\""); rest = substr($0, i + 1); j = index(rest, "\"")
            $0 = substr($0, 1, i) value substr(rest, j)
        }
        { print }
        END { if (n != 1) exit 3 }' "$1"
}

# A path the shipped config names, as installed: it must be one of the files the package
# ships under /usr/share/px4-cas (the asset globs in Cargo.toml) and exist here.
installed_path() {
    local what=$1 rel=$2
    case $rel in
        "") echo ""; return ;;
        /*) die "$config: $what = \"$rel\" is absolute; expected a path in this repository" ;;
        policies/*.json | config/model*.toml) ;;
        *) die "$config: $what = \"$rel\" is not shipped by the package (policies/*.json, config/model*.toml)" ;;
    esac
    [ -f "$rel" ] || die "$config: $what = \"$rel\": no such file"
    echo "$share/$rel"
}

# unit_get KEY: the value of the one KEY= line of the unit.
unit_get() {
    local values
    values=$(grep -E "^$1=" "$unit" | cut -d= -f2-) || true
    [ -n "$values" ] && [ "$(printf '%s\n' "$values" | wc -l)" -eq 1 ] \
        || die "$unit: expected exactly one $1= line"
    echo "$values"
}

logs_dir=$(unit_get LogsDirectory)
case $logs_dir in *[[:space:]/]* | "") die "$unit: LogsDirectory=$logs_dir: expected one plain directory name" ;; esac
exec_start=$(unit_get ExecStart)
read -r exe args <<<"$exec_start"
[ "$args" = "run --config $conffile" ] \
    || die "$unit: ExecStart=$exec_start: expected '<px4-cas> run --config $conffile'"
case $exe in */px4-cas) ;; *) die "$unit: ExecStart=$exec_start: the executable is not px4-cas" ;; esac

policy_file=$(toml_get "$config" policy file) || die "$config: cannot substitute [policy] file"
policy_model=$(toml_get "$config" policy model) || die "$config: cannot substitute [policy] model"
recorder_path=$(toml_get "$config" recorder path) || die "$config: cannot substitute [recorder] path"
new_file=$(installed_path "[policy] file" "$policy_file")
[ -n "$new_file" ] || die "$config: [policy] file is empty"
new_model=$(installed_path "[policy] model" "$policy_model")
new_recorder=/var/log/$logs_dir/flight.jsonl

mkdir -p "$out"
tmp=$(mktemp "$out/.px4-cas.toml.XXXXXX")
trap 'rm -f "$tmp" "$tmp.1" "$tmp.2"' EXIT
{
    echo "# Installed by the px4-cas Debian package: $config with [policy] file, [policy] model and [recorder] path set for this system ($prog)."
    toml_set "$config" policy file "$new_file" \
        | toml_set /dev/stdin policy model "$new_model" \
        | toml_set /dev/stdin recorder path "$new_recorder"
} >"$tmp" || die "substituting $config failed"
# The result must say exactly what was meant.
[ "$(toml_get "$tmp" policy file)" = "$new_file" ] && [ "$(toml_get "$tmp" policy model)" = "$new_model" ] \
    && [ "$(toml_get "$tmp" recorder path)" = "$new_recorder" ] || die "substituting $config gave a wrong result"
[ "$(diff "$config" "$tmp" | grep -c '^>')" -le 4 ] || die "substituting $config changed more than the three keys"
mv "$tmp" "$out/px4-cas.toml"

{
    echo "# Installed by the px4-cas Debian package: $unit with ExecStart= running $bin ($prog)."
    awk -v exe="$exe" -v bin="$bin" '/^ExecStart=/ { sub("^ExecStart=" exe, "ExecStart=" bin) } { print }' "$unit"
} >"$tmp"
[ "$(grep -E '^ExecStart=' "$tmp")" = "ExecStart=$bin run --config $conffile" ] \
    || die "substituting ExecStart= in $unit failed"
mv "$tmp" "$out/px4-cas.service"
chmod 0644 "$out/px4-cas.toml" "$out/px4-cas.service"

echo "$prog: $out/px4-cas.toml: [policy] file = \"$new_file\" (was \"$policy_file\"), model = \"$new_model\" (was \"$policy_model\"), [recorder] path = \"$new_recorder\" (was \"$recorder_path\")" >&2
echo "$prog: $out/px4-cas.service: ExecStart=$bin run --config $conffile (was $exe)" >&2
