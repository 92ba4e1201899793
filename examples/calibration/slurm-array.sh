#!/usr/bin/env bash
# Run a planned campaign as a Slurm job array, one task per case. `run-case` takes its index from
# SLURM_ARRAY_TASK_ID and is idempotent (a case whose result exists is skipped), so the array can be
# resubmitted after a failure or a pre-emption; `demcal campaign status DIR` lists what is left.
#
#   demcal campaign plan examples/calibration/synthetic-campaign.toml --dir runs/synthetic
#   sbatch --array=0-35 examples/calibration/slurm-array.sh runs/synthetic
#   demcal campaign collect runs/synthetic
#
# A throw-away local cluster for trying this (as root): tools/slurm-local.sh all; tests/slurm.rs
# runs a campaign through it.
#SBATCH --job-name=demcal-case
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
exec demcal campaign run-case "$1"
