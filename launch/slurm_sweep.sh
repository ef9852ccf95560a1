#!/usr/bin/env bash
# Seeds (and one dynamic sweep) of TDIL in ONE program on one node with N GPUs (SLURM).
# The runs (seeds x sweep values) are batched over a leading run axis and that axis is
# split over the node's GPUs (jax.sharding, tdil_jax.run.batching.shard_runs): the number of runs
# must be divisible by the number of GPUs. Static settings (batch_size, num_demos,
# hard_negatives, ...) change the compiled program: use launch/static_sweep.sh for those.
#
#   sbatch launch/slurm_sweep.sh                       # hopper, 8 seeds, 1 node x 8 GPUs
#   ENV=walker2d SEEDS=8 SWEEP=beta=0,0.9 sbatch --gpus-per-node=4 launch/slurm_sweep.sh
#
#SBATCH --job-name=tdil-sweep
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=1          # one process drives all GPUs of the node
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=16
#SBATCH --time=24:00:00
#SBATCH --output=runs/slurm-%x-%j.out
set -euo pipefail

ENV=${ENV:-hopper}
SEEDS=${SEEDS:-8}
SWEEP=${SWEEP:-}                      # e.g. beta=0,0.1,0.5,0.9 (runs = SEEDS x values)
STEPS=${STEPS:-}                      # default: the preset's total_env_steps
OUT=${OUT:-runs/${ENV}-seeds${SEEDS}${SWEEP:+-${SWEEP%%=*}}-${SLURM_JOB_ID:-local}}

args=(--env "$ENV" --seeds "$SEEDS" --out "$OUT" --quiet --distributed)
[[ -n "$SWEEP" ]] && args+=(--sweep "$SWEEP")
[[ -n "$STEPS" ]] && args+=(--steps "$STEPS")

mkdir -p runs
# --distributed: jax.distributed.initialize() reads the coordinator / process ids from the
# SLURM environment; with one task per node this is a single process seeing all local GPUs.
srun python -m tdil_jax.train "${args[@]}" "$@"
