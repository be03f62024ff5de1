#!/usr/bin/env bash
# A one-node Slurm on this machine, for the tests and for trying profiles/slurm on a workstation.
#
#   scripts/local_slurm.sh start    install the Debian packages if missing, write the config,
#                                   start munged, slurmctld and slurmd (nothing if already up)
#   scripts/local_slurm.sh stop     stop the three daemons it started (by their PID files)
#   scripts/local_slurm.sh status   say what runs; exit 0 only when the node accepts jobs
#
# Needs root (re-runs itself through sudo otherwise). State, logs and PID files live in
# $SUBSCENE_SLURM_DIR (default /tmp/subscene-slurm); the config goes where every Slurm command
# looks for it, /etc/slurm/slurm.conf, and a config this script did not write is never touched.
# Without accounting (no slurmdbd), so Snakemake must poll with squeue: profiles/slurm does.
# SUBSCENE_SLURM_NO_INSTALL=1 skips the apt-get step. Exit status 3: Slurm cannot be had here
# (packages missing and not installable, or no root).
set -euo pipefail
# The daemons live in /usr/sbin, which a non-login shell or a CI runner may leave off PATH.
export PATH="$PATH:/usr/sbin:/sbin"

STATE=${SUBSCENE_SLURM_DIR:-/tmp/subscene-slurm}
CONF=/etc/slurm/slurm.conf
MARK="# written by subscene scripts/local_slurm.sh"
PACKAGES=(munge slurmctld slurmd slurm-client)
MUNGE_RUN=/run/munge

die() { echo "local_slurm: $*" >&2; exit "${2:-1}"; }

if [ "$(id -u)" != 0 ]; then
  command -v sudo >/dev/null 2>&1 || die "needs root (slurmd runs jobs as their users) and sudo is not installed" 3
  exec sudo --preserve-env=SUBSCENE_SLURM_DIR,SUBSCENE_SLURM_NO_INSTALL "$0" "$@"
fi

install_packages() {
  local missing=() p
  for p in "${PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
  [ ${#missing[@]} -eq 0 ] && return 0
  [ "${SUBSCENE_SLURM_NO_INSTALL:-}" = 1 ] && die "Debian packages missing: ${missing[*]}" 3
  command -v apt-get >/dev/null 2>&1 || die "Debian packages missing (${missing[*]}) and no apt-get here" 3
  echo "local_slurm: installing ${missing[*]}"
  # Package scripts cannot start services in containers; the daemons are started below.
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" \
    || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
         apt-get install -y -qq --no-install-recommends "${missing[@]}"; } \
    || die "apt-get could not install ${missing[*]}" 3
}

# pid_of NAME: the PID in NAME's PID file when that process is alive and is NAME.
pid_of() {
  local f="$STATE/$1.pid" pid
  [ -s "$f" ] || return 1
  pid=$(cat "$f")
  [ -d "/proc/$pid" ] && [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$1" ] && echo "$pid"
}

write_config() {
  if [ -e "$CONF" ] && ! grep -qF "$MARK" "$CONF"; then
    die "$CONF exists and was not written by this script: this machine has its own Slurm; use it"
  fi
  local node host
  host=$(hostname -s)
  # The hardware line as slurmd sees it (CPUs, sockets, cores, RealMemory), minus UpTime.
  node=$(slurmd -C | grep '^NodeName=')
  [ -n "$node" ] || die "slurmd -C printed no NodeName line"
  mkdir -p "$STATE/ctld" "$STATE/spool" /etc/slurm
  cat > "$CONF.tmp" <<EOF
$MARK
# One node, no cgroups, no accounting database: enough to run Snakemake's slurm executor.
ClusterName=subscene
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/spool
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
# Finished jobs stay visible to squeue for an hour: Snakemake reads their end state there
# (it needs >= 3x its first check interval), and the test checks every job of a run.
MinJobAge=3600
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=local Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
  mv "$CONF.tmp" "$CONF"
}

munge_works() { munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; }

start_munge() {
  # munged's socket is where Slurm's auth/munge looks: /run/munge/munge.socket.2. A munged
  # that already answers there (this script's or the system's) is used as it is.
  if munge_works; then return 0; fi
  if [ ! -s /etc/munge/munge.key ]; then
    mungekey --create --keyfile=/etc/munge/munge.key
  fi
  chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
  mkdir -p "$MUNGE_RUN" "$STATE/munge"
  chown munge:munge "$MUNGE_RUN" "$STATE/munge"
  chmod 755 "$MUNGE_RUN"
  runuser -u munge -- munged --pid-file="$STATE/munge/munged.pid" \
    --log-file="$STATE/munge/munged.log" --seed-file="$STATE/munge/munged.seed" \
    </dev/null >/dev/null 2>&1 9>&-
  cp "$STATE/munge/munged.pid" "$STATE/munged.pid"
}

status() {
  local name pid ok=0
  if pid=$(pid_of munged); then echo "munged running (pid $pid)";
  elif munge_works; then echo "munged running (not started here)";
  else echo "munged not running"; ok=1; fi
  for name in slurmctld slurmd; do
    if pid=$(pid_of "$name"); then echo "$name running (pid $pid)"; else echo "$name not running"; ok=1; fi
  done
  [ $ok = 0 ] || return 1
  local state
  state=$(sinfo -h -o %t 2>/dev/null | head -1)
  echo "node state: ${state:-unknown}"
  case "$state" in idle|mix|alloc|comp) return 0 ;; *) return 1 ;; esac
}

start() {
  if status >/dev/null 2>&1; then echo "local_slurm: already running"; status; return 0; fi
  install_packages
  write_config
  start_munge
  # Daemons get no terminal and not the lock: a caller reading our output must see EOF.
  [ -n "$(pid_of slurmctld)" ] || slurmctld </dev/null >/dev/null 2>&1 9>&-
  [ -n "$(pid_of slurmd)" ] || slurmd </dev/null >/dev/null 2>&1 9>&-
  local i
  for i in $(seq 1 60); do
    if status >/dev/null 2>&1; then status; return 0; fi
    sleep 0.5
  done
  status || true
  die "the node did not become idle in 30 s; see $STATE/slurmctld.log and $STATE/slurmd.log"
}

stop() {
  local name pid i
  for name in slurmd slurmctld munged; do
    pid=$(pid_of "$name") || continue
    kill "$pid"
    for i in $(seq 1 40); do [ -d "/proc/$pid" ] || break; sleep 0.25; done
    if [ -d "/proc/$pid" ]; then kill -9 "$pid"; fi
    echo "$name stopped (pid $pid)"
  done
  rm -f "$STATE/munged.pid"
}

mkdir -p "$STATE"
exec 9>"$STATE/.lock"
flock 9  # one start/stop at a time (tests of two checkouts may call it together)
case "${1:-}" in
  start) start ;;
  stop) stop ;;
  status) status ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac
