#!/usr/bin/env bash
# Runs the paper's TDIL variants on one environment as separate programs, one after another.
# Usage: launch/variants.sh [ENV] [STEPS] [extra train args...]
set -euo pipefail
env=${1:-hopper}; steps=${2:-1000000}; shift $(( $# > 2 ? 2 : $# )) || true
for variant in tdil+bc tdil+irl tdil; do
  python -m tdil_jax.train --env "$env" --steps "$steps" --variant "$variant" \
    --out "runs/${env}-${variant}" "$@"
done
python -m tdil_jax.train --env "$env" --steps "$steps" --no-hard-negatives \
  --out "runs/${env}-tdil+bc-no-hard" "$@"
