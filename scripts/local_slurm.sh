#!/usr/bin/env bash
# A one-node Slurm on this machine, for the tests, CI and a newcomer trying `--backend slurm` (issue 33).
#
#   scripts/local_slurm.sh [start]   install slurm-wlm and munge if missing (Debian/Ubuntu, as root), write
#                                    /etc/slurm/slurm.conf naming this host with its cores and memory, start munged,
#                                    slurmctld and slurmd without systemd, and wait until sinfo shows the node idle.
#                                    On a cluster that is up already: says so and does nothing.
#   scripts/local_slurm.sh stop      stop the daemons this script started (by their pid files; nothing by name).
#   scripts/local_slurm.sh status    one line: up (node state) or down; exit 0 when up, 1 when down.
#
# Exit status: 0 done; 1 failed (a daemon did not come up: see the log it names); 2 this machine cannot run it
# (not root, no apt-get, a slurm.conf this script did not write): the tests skip on 2 unless HARNESS_TEST_SLURM=1.
#
# The cluster: one partition `debug` (the default), accounting off (sacct only warns; MinJobAge keeps finished jobs
# visible to squeue/scontrol for 300 s), ProctrackType=proctrack/linuxproc, TaskPlugin=task/none (no cgroups), the
# daemons as root. `scontrol requeue` puts a job back with a BeginTime delay of about two minutes: a test lifts it with
# `scontrol update JobId=ID StartTime=now`.
set -u -o pipefail

CONF=/etc/slurm/slurm.conf
MARK="# written by scripts/local_slurm.sh"
STATE=/run/local_slurm            # one file per daemon this script started: `stop` stops only those
LOGS=/var/log/slurm
PARTITION=debug
WAIT_S=${LOCAL_SLURM_WAIT_S:-30}

say() { echo "local slurm: $*"; }
cannot() { say "cannot start here: $*" >&2; exit 2; }
fail() { say "failed: $*" >&2; exit 1; }

now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

alive() { [ -f "$1" ] && kill -0 "$(cat "$1" 2>/dev/null)" 2>/dev/null; }

node_name() { hostname -s; }

node_state() {  # the node's state as sinfo says it (idle, mixed, allocated, down, ...), empty when slurmctld does not answer
    command -v sinfo >/dev/null 2>&1 || return 0
    timeout 5 sinfo -h -N -n "$(node_name)" -o %T 2>/dev/null | head -1 | tr -d '*~#'
}

up() {  # slurmctld (of this host's pid file) answers and the node takes jobs
    alive /run/slurmctld.pid || return 1
    case "$(node_state)" in idle|mixed|allocated|completing) return 0 ;; *) return 1 ;; esac; }

install() {
    command -v slurmctld >/dev/null 2>&1 && command -v munged >/dev/null 2>&1 && return 0
    command -v apt-get >/dev/null 2>&1 || cannot "slurm-wlm and munge are not installed and there is no apt-get to install them"
    local t0; t0=$(now)
    say "installing slurm-wlm and munge (apt-get, about a minute)"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurm-wlm munge; } \
        >/tmp/local_slurm_apt.log 2>&1 || fail "apt-get install slurm-wlm munge (see /tmp/local_slurm_apt.log)"
    say "installed slurm-wlm $(dpkg-query -W -f='${Version}' slurm-wlm) and munge in $(since "$t0") s"
}

write_conf() {
    if [ -f "$CONF" ] && ! grep -qxF "$MARK" "$CONF"; then
        cannot "$CONF exists and was not written by this script (a real cluster's?); it is left as it is"
    fi
    local node line
    node=$(node_name)
    line=$(slurmd -C 2>/dev/null | head -1)  # NodeName=... CPUs=... RealMemory=...: what slurmd itself will find
    case "$line" in NodeName=*) ;; *) fail "slurmd -C printed no node line" ;; esac
    mkdir -p /etc/slurm "$LOGS" /var/spool/slurmctld /var/spool/slurmd "$STATE"
    local tmp="$CONF.tmp.$$"
    cat >"$tmp" <<EOF
$MARK
# A one-node cluster on $node for tests and trials; rewritten on every start.
ClusterName=local
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=$LOGS/slurmctld.log
SlurmdLogFile=$LOGS/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
DefMemPerCPU=1000
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
MinJobAge=300
KillWait=30
SchedulerType=sched/backfill
${line/NodeName=$node/NodeName=$node NodeAddr=127.0.0.1} State=UNKNOWN
PartitionName=$PARTITION Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
    mv "$tmp" "$CONF"
}

start_munged() {
    if munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then return 0; fi  # one answers already (ours or the system's)
    mkdir -p /run/munge /var/log/munge /var/lib/munge
    chown munge:munge /run/munge /var/log/munge /var/lib/munge
    chmod 0755 /run/munge
    if [ ! -s /etc/munge/munge.key ]; then
        mungekey --create --keyfile=/etc/munge/munge.key >/dev/null 2>&1 || fail "mungekey --create"
        chown munge:munge /etc/munge/munge.key && chmod 0400 /etc/munge/munge.key
    fi
    runuser -u munge -- /usr/sbin/munged 9>&- || fail "munged did not start (see /var/log/munge/munged.log)"
    for _ in $(seq 50); do
        munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && { touch "$STATE/munged"; return 0; }
        sleep 0.1
    done
    fail "munged started but does not answer (see /var/log/munge/munged.log)"
}

start_daemon() {  # name pidfile
    alive "$2" && return 0
    "/usr/sbin/$1" 9>&- || fail "$1 did not start (see $LOGS/$1.log)"  # 9>&-: the daemon does not hold the script's lock
    for _ in $(seq 50); do alive "$2" && { touch "$STATE/$1"; return 0; }; sleep 0.1; done
    fail "$1 did not stay up (see $LOGS/$1.log)"
}

start() {
    [ "$(id -u)" = 0 ] || cannot "not root (the daemons and /etc/slurm need root)"
    if up && [ -f "$CONF" ] && grep -qxF "$MARK" "$CONF"; then
        say "already running (node $(node_name) $(node_state), partition $PARTITION); nothing done"
        return 0
    fi
    install
    local t0; t0=$(now)
    write_conf
    start_munged
    start_daemon slurmctld /run/slurmctld.pid
    start_daemon slurmd /run/slurmd.pid
    local deadline=$(( $(date +%s) + WAIT_S )) state=""
    while [ "$(date +%s)" -lt "$deadline" ]; do
        state=$(node_state)
        case "$state" in
            idle|mixed|allocated|completing) break ;;
            down|drained|draining|fail) scontrol update NodeName="$(node_name)" State=RESUME >/dev/null 2>&1 ;;  # stale state of an earlier start
        esac
        sleep 0.2
    done
    up || fail "the node is '${state:-not listed}' after ${WAIT_S} s (see $LOGS/slurmctld.log and $LOGS/slurmd.log)"
    say "started munged, slurmctld, slurmd in $(since "$t0") s; node $(node_name) $(node_state) ($(sed -n 's/.*\(CPUs=[0-9]*\).*\(RealMemory=[0-9]*\).*/\1 \2 MB/p' "$CONF")), partition $PARTITION"
}

stop_one() {  # name pidfile
    [ -f "$STATE/$1" ] || return 1
    local pid
    pid=$(cat "$2" 2>/dev/null || true)
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
        kill "$pid"
        for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
    fi
    rm -f "$STATE/$1"
    return 0
}

stop() {
    [ "$(id -u)" = 0 ] || cannot "not root"
    local stopped=() jobs
    if alive /run/slurmctld.pid && [ -f "$STATE/slurmctld" ]; then  # its jobs end first: no trial trains on without a cluster
        jobs=$(timeout 5 squeue -h -o %A 2>/dev/null | sort -u | paste -sd " ")
        if [ -n "${jobs// /}" ]; then
            scancel $jobs 2>/dev/null
            for _ in $(seq 450); do [ -z "$(timeout 5 squeue -h -o %A 2>/dev/null)" ] && break; sleep 0.1; done
            say "cancelled job(s) $jobs"
        fi
    fi
    stop_one slurmd /run/slurmd.pid && stopped+=(slurmd)
    stop_one slurmctld /run/slurmctld.pid && stopped+=(slurmctld)
    stop_one munged /run/munge/munged.pid && stopped+=(munged)
    if [ ${#stopped[@]} -eq 0 ]; then
        say "not running (no daemon this script started); nothing to stop"
    else
        say "stopped ${stopped[*]}"
    fi
}

status() {
    if up; then say "up (node $(node_name) $(node_state))"; else say "down"; return 1; fi
}

serialized() {  # one start or stop at a time on this machine (two test workers may ask together): the second waits, then finds it up
    mkdir -p "$STATE" && exec 9>"$STATE/.lock" && flock 9 || fail "cannot lock $STATE/.lock"
    "$@"
}

case "${1:-start}" in
    start) serialized start ;;
    stop) serialized stop ;;
    status) status ;;
    *) echo "usage: scripts/local_slurm.sh [start|stop|status]" >&2; exit 2 ;;
esac
