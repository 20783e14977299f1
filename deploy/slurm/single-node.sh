#!/usr/bin/env bash
# A throw-away single-node Slurm cluster under one directory, for the deploy
# tests and for trying the sbatch scripts on a laptop. No systemd: munged,
# slurmctld -D and slurmd -D run as background processes with pid files.
#   deploy/slurm/single-node.sh start DIR   # prints: export SLURM_CONF=DIR/slurm.conf
#   deploy/slurm/single-node.sh stop DIR    # stops every daemon it started, by pid
# Needs Debian's slurmctld, slurmd, slurm-client and munge (root, or a user
# allowed to run slurmd).
set -euo pipefail
CMD=${1:?usage: single-node.sh start|stop DIR}
DIR=${2:?usage: single-node.sh start|stop DIR}

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1]); s.close()'
}

stop_pid() {
  local f=$1
  [ -f "$f" ] || return 0
  local pid
  pid=$(cat "$f")
  if kill -0 "$pid" 2>/dev/null; then
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
  fi
  rm -f "$f"
}

case "$CMD" in
  start)
    mkdir -p "$DIR"/{state,spool,log,munge,run}
    DIR=$(cd "$DIR" && pwd)
    chmod 0755 "$DIR/munge"
    HOST=$(hostname -s)
    CPUS=$(nproc)
    MEM=$(awk '/MemTotal/{print int($2/1024*0.8)}' /proc/meminfo)
    CTL_PORT=$(free_port)
    D_PORT=$(free_port)
    # munge: a private key and socket for this cluster only.
    dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none
    chmod 0400 "$DIR/munge/munge.key"
    munged --force --key-file="$DIR/munge/munge.key" --socket="$DIR/munge/munge.socket" \
      --pid-file="$DIR/run/munged.pid" --log-file="$DIR/log/munged.log" \
      --seed-file="$DIR/munge/munge.seed"
    cat > "$DIR/slurm.conf" <<CONF
ClusterName=mtmarl-test
SlurmctldHost=$HOST
SlurmctldPort=$CTL_PORT
SlurmdPort=$D_PORT
SlurmUser=$(id -un)
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$DIR/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/run/slurmctld.pid
SlurmdPidFile=$DIR/run/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
GresTypes=gpu
KillWait=5
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM Gres=gpu:1 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=FORCE:4
CONF
    # A pretend GPU so --gres=gpu:1 schedules on a machine without one.
    echo "NodeName=$HOST Name=gpu File=/dev/null" > "$DIR/gres.conf"
    export SLURM_CONF=$DIR/slurm.conf
    slurmctld -D -f "$DIR/slurm.conf" > "$DIR/log/slurmctld.out" 2>&1 &
    echo $! > "$DIR/run/slurmctld.bg.pid"
    slurmd -D -f "$DIR/slurm.conf" > "$DIR/log/slurmd.out" 2>&1 &
    echo $! > "$DIR/run/slurmd.bg.pid"
    for _ in $(seq 100); do
      if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
        echo "export SLURM_CONF=$DIR/slurm.conf"
        exit 0
      fi
      sleep 0.2
    done
    echo "single-node.sh: Slurm did not come up; logs in $DIR/log" >&2
    tail -n 20 "$DIR"/log/*.log "$DIR"/log/*.out >&2 || true
    exit 1
    ;;
  stop)
    [ -d "$DIR" ] || exit 0
    stop_pid "$DIR/run/slurmd.bg.pid"
    stop_pid "$DIR/run/slurmctld.bg.pid"
    stop_pid "$DIR/run/munged.pid"
    ;;
  *)
    echo "usage: single-node.sh start|stop DIR" >&2
    exit 2
    ;;
esac
