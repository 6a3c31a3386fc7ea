#!/usr/bin/env bash
# Provisioning of the single-node SLURM test (tests/test_workflow_slurm.py), run by
# `make slurm-conf` (part of `make test`, after `make sysdeps` installed munge and SLURM):
#   * a munge key, if there is none;
#   * /etc/slurm/slurm.conf for one node on localhost (this machine's CPUs, 80 % of its memory),
#     state, spool, pid and log files under /var/lib/pilefit-slurm.
# The conf must be at Debian's default path: srun inside a job does not get SLURM_CONF.
# MessageTimeout=2 (default 10): while no slurmctld runs, every SLURM client call waits about
# MessageTimeout - 1 s, and the SLURM executor plugin runs `scontrol show config` when Snakemake
# imports it, i.e. at every snakemake start (measured: 9.0 s with the default, 1.0 s with 2).
# Does nothing (and says why) unless run as root with SLURM installed; never replaces a slurm.conf
# it did not write. The test starts and stops the daemons itself and skips, naming this target,
# when the conf is absent.
set -euo pipefail

CONF=/etc/slurm/slurm.conf
DIR=/var/lib/pilefit-slurm
# the test recognises the conf by this first line
MARKER="# written by pilefit's .ci/slurm-conf.sh (make slurm-conf) for tests/test_workflow_slurm.py"

say() { echo "slurm-conf: $*"; }

if [ "$(id -u)" != 0 ]; then
    say "not root: no $CONF written (the SLURM test will skip)"; exit 0
fi
for b in slurmctld slurmd sbatch munged; do
    if ! command -v "$b" >/dev/null; then
        say "$b not found (make sysdeps installs munge and SLURM): no $CONF written"; exit 0
    fi
done
if [ -e "$CONF" ] && [ "$(head -n 1 "$CONF")" != "$MARKER" ]; then
    say "$CONF exists and is not pilefit's (a real SLURM configuration): left alone"; exit 0
fi

if [ ! -s /etc/munge/munge.key ]; then
    if command -v mungekey >/dev/null; then
        mungekey --create
    else
        mkdir -p /etc/munge
        head -c 1024 /dev/urandom > /etc/munge/munge.key
    fi
    chmod 400 /etc/munge/munge.key
    say "created /etc/munge/munge.key"
fi

node=$(hostname -s)
cpus=$(nproc)
mem_mb=$(awk '/^MemTotal:/ {printf "%d", $2 / 1024 * 0.8}' /proc/meminfo)
mkdir -p "$DIR/state" "$DIR/spool" "$(dirname "$CONF")"
tmp=$(mktemp "$CONF.tmp-XXXXXX")
cat > "$tmp" <<EOF
$MARKER
ClusterName=pilefit-test
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
SlurmctldPort=16817
SlurmdPort=16818
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/slurmctld.log
SlurmdLogFile=$DIR/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
MessageTimeout=2
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
chmod 644 "$tmp"
mv -f "$tmp" "$CONF"
say "wrote $CONF (node $node, $cpus CPUs, $mem_mb MB)"
