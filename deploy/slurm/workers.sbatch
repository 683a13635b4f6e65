#!/usr/bin/env bash
# evovis workers as a Slurm job array: one worker per array task, each on a core of its own.
#
#   export EVOVIS_DB=postgres://evovis:SECRET@db.example.org:5432/evovis
#   export EVOVIS_STORE=s3://evovis-artifacts/lab      # plus AWS_* credentials
#   sbatch --array=1-32 workers.sbatch
#
# Tasks share nothing but the database and the store, so any node will do. --until-idle ends a
# task once the queue is empty (no idle allocation). At the time limit Slurm sends SIGTERM
# (--signal asks for it 60 s early): the worker hands its job back for another task to resume.
#SBATCH --job-name=evovis-worker
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=04:00:00
#SBATCH --signal=B:TERM@60
#SBATCH --output=evovis-worker-%A_%a.log
set -euo pipefail
: "${EVOVIS_DB:?set EVOVIS_DB to the shared PostgreSQL}"
: "${EVOVIS_STORE:?set EVOVIS_STORE to the shared s3:// store}"
export EVOVIS_VENV="${EVOVIS_VENV:-$HOME/evovis/.venv}"
export HOSTNAME="$(hostname)-${SLURM_ARRAY_JOB_ID:-0}-${SLURM_ARRAY_TASK_ID:-0}"
scratch="${TMPDIR:-/tmp}/evovis-${SLURM_JOB_ID:-$$}"
mkdir -p "$scratch" && cd "$scratch"
# exec, so the SIGTERM reaches the worker itself.
exec "${EVOVIS_BIN:-$HOME/evovis/target/release/evovis}" worker --until-idle --lease-secs 30 --stop-within 20
