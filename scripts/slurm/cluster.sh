#!/usr/bin/env bash
# cluster.sh — a throwaway single-node Slurm cluster on this machine, for tests.
#
# Why this exists: the campaign can fan its runs out as a Slurm array job
# (sbatch --array=...). Mocking sbatch only proves that we print the command we
# meant to print; this script starts a *real* Slurm (Debian's slurmctld + slurmd
# + munge, Slurm 22.05 on Debian 12) on 127.0.0.1, entirely inside a state
# directory, so a test can submit a real array job, wait for it and check what
# every task wrote. It never reads or touches /etc/slurm or /etc/munge and never
# talks to anything but 127.0.0.1.
#
# Usage:
#   scripts/slurm/cluster.sh install            # apt-get the packages if missing (root)
#   scripts/slurm/cluster.sh start STATE_DIR    # write config, start munged/slurmctld/slurmd,
#                                               # wait until the node is idle; prints ONE line
#                                               # on stdout: export SLURM_CONF=STATE_DIR/slurm.conf
#   scripts/slurm/cluster.sh stop STATE_DIR     # cancel jobs, stop the daemons (idempotent)
#   scripts/slurm/cluster.sh status STATE_DIR   # which daemons are up, and sinfo
#
# Typical test:
#   scripts/slurm/cluster.sh install
#   eval "$(scripts/slurm/cluster.sh start "$tmp/slurm")"     # sets SLURM_CONF
#   trap 'scripts/slurm/cluster.sh stop "$tmp/slurm"' EXIT
#   jid=$(sbatch --parsable --array=0-3 --chdir "$tmp/work" --wrap '...')
#   # poll `squeue -h -j "$jid"` until it prints nothing (bounded); no accounting
#   # (sacct) is configured.
#
# Every client command (sbatch, squeue, sinfo, scancel, scontrol) must see
# SLURM_CONF=STATE_DIR/slurm.conf; without it they read /etc/slurm/slurm.conf.
# The munge socket path is in that slurm.conf (AuthInfo=socket=...), so clients
# need nothing else. For the munge/unmunge CLI use -S STATE_DIR/munge/munge.socket.2.
#
# What `start` sets up (all under STATE_DIR, made absolute):
#   slurm.conf           one node named `hostname -s`, NodeAddr=127.0.0.1, CPUs=`nproc`,
#                        RealMemory=min(1024 MB, MemTotal), SlurmctldHost=localhost(127.0.0.1)
#                        (slurmctld accepts "localhost" whatever the host name is),
#                        select/cons_tres + CR_CPU (each array task takes 1 CPU, so
#                        `nproc` tasks run at once), proctrack/linuxproc, task/none,
#                        no cgroups, no accounting, partition "debug" (default);
#                        slurmctld and slurmd listen on 127.0.0.1 only (NoInAddrAny).
#   munge/               fresh key each start (munge.key), munge.socket.2, munged.{pid,log,seed}
#   ctld/  spool/        slurmctld StateSaveLocation, slurmd SlurmdSpoolDir
#   log/   run/          slurmctld.log slurmd.log, slurmctld.pid slurmd.pid
#   ports                the two TCP ports chosen (see below)
# `start` always begins clean: it stops daemons of this STATE_DIR that are still up and
# starts slurmctld with -c (no recovered jobs). On failure it prints the logs, stops what
# it started and exits non-zero (STATE_DIR is kept for inspection).
#
# Ports: SlurmctldPort and SlurmdPort are picked on each start, starting from a base
# derived from STATE_DIR's path in 20000-29998 and moving up until neither port is in
# LISTEN state (checked in /proc/net/tcp{,6}). Override with SLURM_CLUSTER_CTLD_PORT and
# SLURM_CLUSTER_SLURMD_PORT. The chosen ones are written to STATE_DIR/ports.
#
# Other knobs (environment): SLURM_CLUSTER_TIMEOUT (seconds to wait for the node to be
# idle, default 60), SLURM_CLUSTER_NODE (node name, default `hostname -s`, or node1 if
# that is empty, "localhost" or not a plain name; slurmd is started with -N NAME and the
# node is reached at 127.0.0.1, so the name need not resolve).
#
# Caveats: tested as root (SlurmUser/SlurmdUser are set to the calling user; as non-root
# jobs can only run as that user and `install` cannot work). munged is run with --force
# because it otherwise refuses a socket under a directory without o+x for all (a
# `mktemp -d` directory is 0700) or under an insecure parent; so only users who can
# traverse STATE_DIR's parents can submit jobs (fine: the caller is the only user).
# Installing the packages on a systemd machine also enables Debian's own munge/slurm
# services (global config); this script neither uses nor stops them.
#
# Seen on Debian 12 / Slurm 22.05.8 (this machine, 2 CPUs): start ~1-3 s, stop ~2-4 s
# (up to ~15 s when job steps must be killed), a 4-task trivial array ~2-4 s (the
# scheduler starts the next tasks on a ~1 s tick). In every array task Slurm sets
# SLURM_ARRAY_JOB_ID, SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_COUNT, SLURM_ARRAY_TASK_MIN,
# SLURM_ARRAY_TASK_MAX, SLURM_ARRAY_TASK_STEP (SLURM_JOB_ID is the task's own job id).
# "mpi/pmix ... can not load PMIx library" errors in the logs are harmless.
set -euo pipefail

PROG=cluster.sh
PKGS=(slurmctld slurmd slurm-client munge)
DAEMONS=(slurmd slurmctld munged)   # stop order

log() { printf '%s: %s\n' "$PROG" "$*" >&2; }
die() { printf '%s: error: %s\n' "$PROG" "$*" >&2; exit 1; }

usage() {
    sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "$0" >&2
    exit 2
}

# ---------------------------------------------------------------- helpers

# alive PID: true if the process exists and is not a zombie. (PID 1 of this kind
# of container reaps orphans only lazily, so killed daemons can linger as zombies
# for seconds; `kill -0` would call them alive.)
alive() {
    local pid=$1 st
    [[ $pid =~ ^[0-9]+$ ]] || return 1
    st=$(sed -n 's/^.*) \([A-Za-z]\).*$/\1/p' "/proc/$pid/stat" 2>/dev/null) || return 1
    [[ -n $st && $st != Z && $st != X ]]
}

comm_of() { cat "/proc/$1/comm" 2>/dev/null || true; }

pidfile_of() {
    case $1 in
        munged) echo "$S/munge/munged.pid" ;;
        slurmctld) echo "$S/run/slurmctld.pid" ;;
        slurmd) echo "$S/run/slurmd.pid" ;;
    esac
}

# pid of daemon NAME of this STATE_DIR if it is running, from its pid file.
daemon_pid() {
    local f pid
    f=$(pidfile_of "$1")
    [[ -r $f ]] || return 1
    pid=$(tr -dc 0-9 <"$f")
    alive "$pid" || return 1
    [[ $(comm_of "$pid") == "$1"* ]] || return 1
    echo "$pid"
}

# pids of processes that belong to this STATE_DIR's cluster:
#  - munged/slurmctld/slurmscriptd/slurmd/slurmstepd whose command line names our
#    slurm.conf or munge socket, or whose environment has SLURM_CONF=our slurm.conf;
#  - any other process whose environment has SLURM_CONF=our slurm.conf AND a
#    SLURM_JOB_ID (a job's processes left behind), except this script and its
#    ancestors (the caller's shell exports SLURM_CONF too, but has no SLURM_JOB_ID
#    unless it runs inside a job of this very cluster).
stray_pids() {
    local d pid comm env p keep=" "
    p=$$
    while [[ $p =~ ^[0-9]+$ && $p -gt 1 ]]; do
        keep+="$p "
        p=$(sed -n 's/^.*) [A-Za-z] \([0-9]*\) .*$/\1/p' "/proc/$p/stat" 2>/dev/null || true)
    done
    for d in /proc/[0-9]*; do
        pid=${d#/proc/}
        [[ $keep == *" $pid "* ]] && continue
        alive "$pid" || continue
        comm=$(comm_of "$pid")
        env=$(tr '\0' '\n' 2>/dev/null <"$d/environ" || true)
        case $comm in
            munged|slurmctld|slurmscriptd|slurmd|slurmstepd)
                if tr '\0' '\n' 2>/dev/null <"$d/cmdline" | grep -qxF -e "$S/slurm.conf" -e "--socket=$S/munge/munge.socket.2" \
                   || grep -qxF "SLURM_CONF=$S/slurm.conf" <<<"$env"; then
                    echo "$pid"
                fi ;;
            *)
                if grep -qxF "SLURM_CONF=$S/slurm.conf" <<<"$env" && grep -q '^SLURM_JOB_ID=' <<<"$env"; then
                    echo "$pid"
                fi ;;
        esac
    done
}

# wait_gone SECONDS PID...: true once none of the PIDs is alive.
wait_gone() {
    local secs=$1 i p any; shift
    for ((i = 0; i < secs * 5; i++)); do
        any=
        for p in "$@"; do alive "$p" && { any=1; break; }; done
        [[ -z $any ]] && return 0
        sleep 0.2
    done
    return 1
}

set_state_dir() {
    [[ -n ${1:-} ]] || die "missing STATE_DIR (usage: $PROG $CMD STATE_DIR)"
    mkdir -p -- "$1" || die "cannot create state directory $1"
    S=$(cd -- "$1" && pwd -P)
    [[ $S != *[[:space:]]* ]] || die "STATE_DIR must not contain whitespace: $S"
    [[ $S != / ]] || die "STATE_DIR must not be /"
    export SLURM_CONF=$S/slurm.conf
}

have_cmds() {
    local c
    for c in munged mungekey munge unmunge slurmctld slurmd slurmstepd sbatch squeue sinfo scontrol scancel; do
        command -v "$c" >/dev/null 2>&1 || PATH=$PATH:/usr/sbin:/sbin command -v "$c" >/dev/null 2>&1 || return 1
    done
}

# port_listening PORT: true if something LISTENs on TCP PORT (any address).
port_listening() {
    local hex
    hex=$(printf '%04X' "$1")
    awk -v p=":$hex" 'NR > 1 && $4 == "0A" && substr($2, length($2) - 4) == p { f = 1 } END { exit !f }' \
        /proc/net/tcp /proc/net/tcp6 2>/dev/null
}

pick_ports() {
    if [[ -n ${SLURM_CLUSTER_CTLD_PORT:-} || -n ${SLURM_CLUSTER_SLURMD_PORT:-} ]]; then
        CTLD_PORT=${SLURM_CLUSTER_CTLD_PORT:?set both SLURM_CLUSTER_CTLD_PORT and SLURM_CLUSTER_SLURMD_PORT}
        SLURMD_PORT=${SLURM_CLUSTER_SLURMD_PORT:?set both SLURM_CLUSTER_CTLD_PORT and SLURM_CLUSTER_SLURMD_PORT}
        port_listening "$CTLD_PORT" && die "port $CTLD_PORT (SLURM_CLUSTER_CTLD_PORT) is already in use"
        port_listening "$SLURMD_PORT" && die "port $SLURMD_PORT (SLURM_CLUSTER_SLURMD_PORT) is already in use"
        return 0
    fi
    local base i
    base=$(( 20000 + ( $(printf '%s' "$S" | cksum | cut -d' ' -f1) % 5000 ) * 2 ))
    for ((i = 0; i < 200; i++)); do
        CTLD_PORT=$(( base + 2 * i )); SLURMD_PORT=$(( CTLD_PORT + 1 ))
        (( SLURMD_PORT < 30000 )) || { CTLD_PORT=$(( CTLD_PORT - 10000 )); SLURMD_PORT=$(( CTLD_PORT + 1 )); }
        port_listening "$CTLD_PORT" || port_listening "$SLURMD_PORT" || return 0
    done
    die "no free pair of TCP ports found near $base"
}

print_logs() {
    local f
    for f in "$S/log/start.out" "$S/munge/munged.log" "$S/log/slurmctld.log" "$S/log/slurmd.log"; do
        echo "----- $f (last 40 lines) -----" >&2
        if [[ -r $f ]]; then tail -n 40 "$f" >&2; else echo "(missing)" >&2; fi
    done
    if daemon_pid slurmctld >/dev/null; then
        echo "----- sinfo -----" >&2
        timeout 10 sinfo -N -l 2>&1 | head -n 20 >&2 || true
        timeout 10 sinfo -R 2>&1 | head -n 20 >&2 || true
    fi
}

fail_start() {
    log "start failed: $*"
    print_logs
    log "stopping what was started (state kept in $S)"
    do_stop >/dev/null 2>&1 || true
    exit 1
}

# ---------------------------------------------------------------- install

do_install() {
    local p missing=()
    for p in "${PKGS[@]}"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
    done
    if ((${#missing[@]} == 0)); then
        have_cmds || die "packages are installed but some slurm/munge commands are missing from PATH"
        return 0
    fi
    [[ $(id -u) == 0 ]] || die "missing packages (${missing[*]}); run '$PROG install' as root"
    command -v apt-get >/dev/null || die "apt-get not found: this script expects Debian"
    log "installing ${missing[*]} with apt-get"
    local out
    out=$(mktemp)
    if ! DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}" >"$out" 2>&1; then
        log "apt-get install failed; running apt-get update and retrying"
        if ! { DEBIAN_FRONTEND=noninteractive apt-get update >>"$out" 2>&1 &&
               DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}" >>"$out" 2>&1; }; then
            tail -n 30 "$out" >&2
            rm -f "$out"
            die "apt-get could not install ${missing[*]}"
        fi
    fi
    rm -f "$out"
    have_cmds || die "installed ${missing[*]} but some slurm/munge commands are still missing"
    log "installed ${missing[*]}"
}

# ---------------------------------------------------------------- start

write_conf() {
    local node=$1 cpus=$2 mem=$3 user
    user=$(id -un)
    cat >"$S/slurm.conf.tmp" <<EOF
# Written by scripts/slurm/cluster.sh for a throwaway single-node test cluster.
# Use with: export SLURM_CONF=$S/slurm.conf
ClusterName=throwaway
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$S/munge/munge.socket.2
StateSaveLocation=$S/ctld
SlurmdSpoolDir=$S/spool/slurmd
SlurmctldPidFile=$S/run/slurmctld.pid
SlurmdPidFile=$S/run/slurmd.pid
SlurmctldLogFile=$S/log/slurmctld.log
SlurmdLogFile=$S/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SwitchType=switch/none
MpiDefault=none
MailProg=/bin/true
SchedulerType=sched/backfill
# schedule batch jobs (and the next array tasks) right away instead of batching for 3 s
SchedulerParameters=batch_sched_delay=0
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SlurmdParameters=config_overrides
# listen on 127.0.0.1 (SlurmctldHost/NodeAddr) only, not on every address
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MinJobAge=60
NodeName=$node NodeHostname=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
    mv -f "$S/slurm.conf.tmp" "$S/slurm.conf"
}

start_munged() {
    rm -f "$S/munge/munge.key" "$S/munge/munge.socket.2" "$S/munge/munge.socket.2.lock" "$S/munge/munged.pid"
    if command -v mungekey >/dev/null 2>&1; then
        mungekey --create --keyfile="$S/munge/munge.key" --bits=1024 >/dev/null 2>&1 ||
            die "mungekey could not create $S/munge/munge.key"
    else
        (umask 077 && dd if=/dev/urandom of="$S/munge/munge.key" bs=128 count=1 status=none) ||
            die "cannot create $S/munge/munge.key"
    fi
    chmod 600 "$S/munge/munge.key"
    # --force: munged otherwise refuses a socket whose ancestors lack o+x (e.g. under a
    # `mktemp -d` dir, mode 0700) or that sit in an insecure directory; here only the
    # calling user (root) talks to it, so those checks only get in the way.
    munged --force --key-file="$S/munge/munge.key" --socket="$S/munge/munge.socket.2" \
        --pid-file="$S/munge/munged.pid" --log-file="$S/munge/munged.log" \
        --seed-file="$S/munge/munged.seed" >>"$S/log/start.out" 2>&1 ||
        fail_start "munged did not start"
    local i
    for ((i = 0; i < 50; i++)); do
        if munge -n -S "$S/munge/munge.socket.2" 2>/dev/null | unmunge -S "$S/munge/munge.socket.2" >/dev/null 2>&1; then
            return 0
        fi
        sleep 0.2
    done
    fail_start "munged does not answer on $S/munge/munge.socket.2 after 10 s"
}

do_start() {
    have_cmds || die "slurm/munge are not installed: run '$PROG install' first"
    local running=0 d
    for d in "${DAEMONS[@]}"; do daemon_pid "$d" >/dev/null && running=1; done
    [[ -n $(stray_pids) ]] && running=1
    if ((running)); then
        log "daemons of $S are still running; stopping them first"
        do_stop
    fi

    local node cpus mem memtotal timeout
    if [[ -n ${SLURM_CLUSTER_NODE:-} ]]; then
        node=$SLURM_CLUSTER_NODE
        [[ $node =~ ^[A-Za-z][A-Za-z0-9_-]*$ ]] || die "SLURM_CLUSTER_NODE='$node' is not a plain node name"
    else
        node=$(hostname -s 2>/dev/null || true)
        if ! [[ $node =~ ^[A-Za-z][A-Za-z0-9_-]*$ ]] || [[ $node == localhost ]]; then
            log "hostname -s gave '$node', not usable as a node name; using 'node1'"
            node=node1
        fi
    fi
    cpus=$(nproc)
    memtotal=$(awk '/^MemTotal:/ { printf "%d", $2 / 1024 }' /proc/meminfo)
    mem=$(( memtotal < 1024 ? memtotal : 1024 ))
    timeout=${SLURM_CLUSTER_TIMEOUT:-60}
    [[ $timeout =~ ^[0-9]+$ ]] || die "SLURM_CLUSTER_TIMEOUT must be a number of seconds"

    mkdir -p "$S/munge" "$S/ctld" "$S/spool/slurmd" "$S/log" "$S/run"
    chmod 755 "$S" "$S/munge"   # munged wants o+x on its socket directory
    : >"$S/log/start.out"
    pick_ports
    printf 'SlurmctldPort=%s\nSlurmdPort=%s\n' "$CTLD_PORT" "$SLURMD_PORT" >"$S/ports"
    write_conf "$node" "$cpus" "$mem"
    log "state in $S; node $node, $cpus CPUs, ${mem} MB; slurmctld port $CTLD_PORT, slurmd port $SLURMD_PORT"

    start_munged

    rm -f "$S/run/slurmctld.pid" "$S/run/slurmd.pid"
    slurmctld -c -f "$S/slurm.conf" >>"$S/log/start.out" 2>&1 || fail_start "slurmctld exited with status $?"
    local i ok=0
    for ((i = 0; i < 75; i++)); do       # 15 s
        if timeout 5 scontrol ping 2>/dev/null | grep -q 'is UP'; then ok=1; break; fi
        daemon_pid slurmctld >/dev/null || { sleep 0.5; daemon_pid slurmctld >/dev/null || fail_start "slurmctld died"; }
        sleep 0.2
    done
    ((ok)) || fail_start "slurmctld does not answer scontrol ping after 15 s"

    slurmd -f "$S/slurm.conf" -N "$node" >>"$S/log/start.out" 2>&1 || fail_start "slurmd exited with status $?"
    local state=
    for ((i = 0; i < timeout * 2; i++)); do
        state=$(timeout 5 sinfo -h -N -n "$node" -o '%T' 2>/dev/null | head -n 1 || true)
        [[ $state == idle ]] && break
        if ((i > 4)); then
            for d in "${DAEMONS[@]}"; do daemon_pid "$d" >/dev/null || fail_start "$d is not running (node state '${state:-?}')"; done
        fi
        sleep 0.5
    done
    [[ $state == idle ]] || fail_start "node $node is '${state:-unknown}', not idle, after ${timeout} s"
    log "cluster up: node $node idle"
    echo "export SLURM_CONF=$S/slurm.conf"
}

# ---------------------------------------------------------------- stop

do_stop() {
    local d pid pids=() jobs i
    # Cancel jobs first so their slurmstepd/job processes end with them.
    if daemon_pid slurmctld >/dev/null && [[ -r $S/slurm.conf ]]; then
        jobs=$(timeout 10 squeue -h -o '%A' 2>/dev/null | sort -u | tr '\n' ' ' || true)
        if [[ -n ${jobs// /} ]]; then
            log "cancelling jobs: $jobs"
            # shellcheck disable=SC2086
            timeout 10 scancel $jobs 2>/dev/null || true
            for ((i = 0; i < 20; i++)); do
                [[ -z $(timeout 5 squeue -h -o '%A' 2>/dev/null || true) ]] && break
                sleep 0.5
            done
        fi
    fi
    for d in "${DAEMONS[@]}"; do
        if pid=$(daemon_pid "$d"); then
            log "stopping $d (pid $pid)"
            kill -TERM "$pid" 2>/dev/null || true
            pids+=("$pid")
            # let slurmd/slurmctld go before munged, which they use while shutting down
            wait_gone 15 "$pid" || true
        fi
    done
    ((${#pids[@]})) && { wait_gone 5 "${pids[@]}" || true; }
    # Anything left that belongs to this STATE_DIR (daemons without pid file, steps).
    mapfile -t pids < <(stray_pids)
    if ((${#pids[@]})); then
        log "terminating leftover processes of $S: ${pids[*]}"
        kill -TERM "${pids[@]}" 2>/dev/null || true
        if ! wait_gone 10 "${pids[@]}"; then
            mapfile -t pids < <(stray_pids)
            ((${#pids[@]})) && { log "killing (SIGKILL) ${pids[*]}"; kill -KILL "${pids[@]}" 2>/dev/null || true; }
            wait_gone 5 "${pids[@]}" || true
        fi
    fi
    mapfile -t pids < <(stray_pids)
    ((${#pids[@]} == 0)) || die "processes of $S still running: ${pids[*]}"
    rm -f "$S/run/slurmctld.pid" "$S/run/slurmd.pid" "$S/munge/munged.pid"
    log "stopped (state dir $S)"
}

do_status() {
    local d pid rc=0
    for d in "${DAEMONS[@]}"; do
        if pid=$(daemon_pid "$d"); then echo "$d: running (pid $pid)"; else echo "$d: stopped"; rc=1; fi
    done
    if ((rc == 0)); then timeout 10 sinfo -N -l || rc=1; fi
    return "$rc"
}

# ---------------------------------------------------------------- main

CMD=${1:-}
case $CMD in
    install) do_install ;;
    start) set_state_dir "${2:-}"; do_start ;;
    stop)
        [[ -n ${2:-} ]] || die "missing STATE_DIR (usage: $PROG stop STATE_DIR)"
        if [[ ! -d $2 ]]; then log "no state directory $2: nothing to stop"; exit 0; fi
        set_state_dir "$2"; do_stop ;;
    status) set_state_dir "${2:-}"; do_status ;;
    -h|--help|help) usage ;;
    *) [[ -n $CMD ]] && log "unknown command '$CMD'"; usage ;;
esac
