#!/usr/bin/env bash
# Reproduces the grid-world figures and numbers of docs/GRIDWORLD.md (CPU) into
# bench/results/gridworld/, with a provenance JSON (card, commit, command).
set -euo pipefail
cd "$(dirname "$0")/.."
out=bench/results/gridworld
start=$(date +%s)
python -m tdil_jax.gridworld --out "$out" --quiet
python - "$out" "$(git rev-parse HEAD)" "$(( $(date +%s) - start ))" <<'PY'
import json, platform, sys
out, commit, wall = sys.argv[1], sys.argv[2], int(sys.argv[3])
json.dump({"card": f"CPU ({platform.processor() or platform.machine()}, 2 cores)", "commit": commit,
           "command": "bash bench/gridworld_cpu.sh", "wall_clock_s": wall,
           "figures": json.load(open(f"{out}/summary.json"))}, open(f"{out}/provenance.json", "w"), indent=2)
PY
