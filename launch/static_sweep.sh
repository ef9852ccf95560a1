#!/usr/bin/env bash
# Settings that change shapes or the program (batch_size, num_demos, hard_negatives,
# hidden sizes, num_envs, ...) cannot share one compiled program: each value is run as a
# separate program, one after another, each with its seeds batched in one program.
# Dynamic settings (beta, alpha_pos, learning rates, ...) belong in --sweep instead.
#
# Usage: launch/static_sweep.sh [ENV] [SEEDS] [extra train args...]
#   launch/static_sweep.sh hopper 4 --steps 500000
set -euo pipefail
env=${1:-hopper}; seeds=${2:-4}; shift $(( $# > 2 ? 2 : $# )) || true

run() {  # run NAME train-args...
  local name=$1; shift
  python -m tdil_jax.train --env "$env" --seeds "$seeds" --quiet --out "runs/${env}-static-${name}" "$@" \
    "${extra[@]}"
}
extra=("$@")

for bs in 256 512 1024; do
  run "batch_size${bs}" --set batch_size="$bs"
done
for n in 1 2 3; do
  run "num_demos${n}" --num-demos "$n"
done
run "hard_negatives" --set hard_negatives=true
run "no_hard_negatives" --no-hard-negatives
