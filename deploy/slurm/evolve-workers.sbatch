#!/bin/bash
# evolve workers as a Slurm job array: each array task is one evolve-worker process with one
# trial thread per CPU Slurm gives it, leasing jobs from the coordinator at URL.
#
#   sbatch [--array=0-N] [--cpus-per-task=C] [--time=HH:MM:SS] evolve-workers.sbatch URL [TOKEN_FILE]
#
# URL is the coordinator's address as the compute nodes reach it (http://host:50051, or
# https:// with a certificate they trust: pass --tls-ca through EVOLVE_WORKER_ARGS).
# TOKEN_FILE holds the coordinator's token (default: $HOME/.evolve/token); keep it readable
# only by you (chmod 600). Workers are stateless: cancel the array (scancel JOBID) whenever you
# like; what a worker did not finish is handed back and done by the others or by the next
# array.
#
# Stopping: at the time limit or on scancel, Slurm sends SIGTERM to every task and SIGKILL
# KillWait seconds later (`scontrol show config | grep KillWait`; 30 s unless the site changed
# it). The worker's drain (--drain-timeout, here EVOLVE_DRAIN_TIMEOUT, default 20 s) is shorter,
# so a worker hands back its unfinished jobs before it can be killed. A site with a KillWait
# below 25 s needs a smaller EVOLVE_DRAIN_TIMEOUT.
#
# Environment read here:
#   EVOLVE_WORKER         the evolve-worker binary (default: evolve-worker on PATH)
#   EVOLVE_DRAIN_TIMEOUT  seconds a stopping worker waits for its trials (default 20)
#   EVOLVE_WORKER_ARGS    more evolve-worker flags, e.g. "--tls-ca ca.pem", or
#                         "--exit-when-done" for an array that ends when the runs (created
#                         first) have all finished
#SBATCH --job-name=evolve-workers
#SBATCH --array=0-3
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --time=24:00:00
#SBATCH --output=evolve-worker-%A_%a.log
set -euo pipefail

server=${1:?usage: sbatch evolve-workers.sbatch URL [TOKEN_FILE]}
token_file=${2:-$HOME/.evolve/token}
worker=${EVOLVE_WORKER:-evolve-worker}
drain=${EVOLVE_DRAIN_TIMEOUT:-20}
if [ ! -r "$token_file" ]; then
  echo "evolve-workers: cannot read the token file $token_file" >&2
  exit 1
fi

echo "evolve-workers: array task ${SLURM_ARRAY_TASK_ID:-0} of job ${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}" \
  "on $(hostname), $SLURM_CPUS_PER_TASK threads, server $server"
# srun does not inherit --cpus-per-task from sbatch (Slurm 22.05 and later): pass it on.
# shellcheck disable=SC2086 # EVOLVE_WORKER_ARGS is a list of flags
exec srun --ntasks=1 --cpus-per-task="$SLURM_CPUS_PER_TASK" \
  "$worker" --server "$server" --token-file "$token_file" \
  --threads "$SLURM_CPUS_PER_TASK" --drain-timeout "$drain" ${EVOLVE_WORKER_ARGS:-}
