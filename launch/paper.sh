#!/usr/bin/env bash
# The paper's tables, reproduced on our MJX tasks with our demos (docs/FIDELITY.md):
#
#   launch/paper.sh [--fast] [--seeds N] [--steps N] [--out DIR] [--dry-run] TABLE ENV... [-- TRAIN ARGS]
#
# TABLE: main (Table 2's TDIL columns: R_TDIL + BC and R_agg), ablation (no BC, no hard
# negatives), alpha (alpha grid with the TD accuracies), beta (beta grid), demos (1/2/3
# demos), blind (last / oracle / blind selection and the decrease ratio), or all.
# Defaults: 5 seeds in one program per variant, 3M env steps, the authors' setting
# (--config reference); --fast uses the env's fast preset. Each program writes
# runs/paper/<table>/<env>/<variant>/; identical programs of several tables run once and are
# linked. Then render a table with
#
#   python -m tdil_jax.report runs/paper/<table>
#
#   launch/paper.sh main hopper walker2d
#   launch/paper.sh all hopper --fast --dry-run          # print every command, run nothing
set -euo pipefail
exec python -m tdil_jax.paper "$@"
