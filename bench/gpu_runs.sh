#!/bin/bash
# Train programs side by side on the device machine and bring their run folders back, a file each.
#
#   bash bench/gpu_runs.sh SECONDS NAME "TRAIN ARGS" [NAME "TRAIN ARGS" ...]
#
# Each NAME runs `python3 -m tdil_jax.train TRAIN ARGS --time-limit SECONDS --out /tmp/gpu_runs/NAME`
# (the time limit ends it cleanly between chunks, its metrics and selected models written; `timeout`
# kills it at SECONDS + 60 should a chunk run past that, so the packing below still runs); where
# TRAIN ARGS begins with `bench/` it is a bench script instead, `python3 ARGS --out /tmp/gpu_runs/NAME`,
# stopped by `timeout` at SECONDS + 60 (a script without --time-limit, e.g. brax's sac.train,
# leaves what it wrote so far); all
# run at once, each with an equal share of the GPU's memory (three at JAX's default 75 % each ran
# out of it). Each program's folder, its log with the wall clock, and its oracle models (not the
# resumable states, other selected models or policies/: tens of MB, over the 16 MiB a returned
# file may have) are packed into $OUT/NAME.tar.gz, the card's name into $OUT/card.tar.gz (the
# device tool returns 8 files at most: up to 7 programs). Run from the repository root after
# the install line of ../shared/tools/device-wheels.sh. The working tree travels whole: with the
# wheels it is near the tool's 64 MiB, so bench/results may have to stay behind for the call.
# Measured (H100, 2026-12-22): four one-env SAC programs side by side (ours on halfcheetah, 3
# seeds vmapped, and brax's sac.train for 3 seeds) wrote no evaluation past step 0 in 530 s.
# A one-env program is bound by kernel launches: the GPU pays only for many runs in one program.
# Measured (H100, session 25): four programs side by side took 164-175 s per 5,000-env-step chunk
# each (two: 70-100 s, one alone: 25-35 s), so the call hit the 600 s limit first; one program alone (hopper, 12 runs)
# did 40k env steps in 369 s with compile. Put the runs in one program (--seeds, --sweep) if you can.
set -u
limit=$1; shift
root=/tmp/gpu_runs
mkdir -p "$root" "${OUT:-/tmp/out}"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$root/card.txt" 2>&1
git rev-parse --short HEAD > "$root/commit.txt" 2>/dev/null || true
# each JAX process would take 75 % of the GPU's memory at start: share it between the programs
export XLA_PYTHON_CLIENT_MEM_FRACTION=$(python3 -c "print(round(0.9 / max(1, $# // 2), 2))")
pids=()
while [ $# -ge 2 ]; do
  name=$1; args=$2; shift 2
  if [[ $args == bench/* ]]; then cmd="timeout $(( limit + 60 )) python3 $args --out $root/$name"
  else cmd="timeout -k 10 $(( limit + 60 )) python3 -m tdil_jax.train $args --time-limit $limit --out $root/$name"; fi
  echo "$cmd" > "$root/$name.command"
  ( start=$(date +%s)
    $cmd > "$root/$name.log" 2>&1
    echo "rc=$? wall_s=$(( $(date +%s) - start ))" >> "$root/$name.log" ) &
  pids+=($!)
done
wait "${pids[@]}"
tail -n 3 "$root"/*.log
# one file per program (the tool returns 8 files of 16 MiB at most), the oracle models only
for c in "$root"/*.command; do
  n=$(basename "$c" .command)
  mkdir -p "$root/$n"
  tar -czf "${OUT:-/tmp/out}/$n.tar.gz" --exclude="./$n/run*/checkpoints" --exclude="./$n/policies" \
      --exclude="./$n/best_blind" --exclude="./$n/best_last" --exclude="./$n/tb" -C "$root" "./$n" "./$n.log" "./$n.command"
done
tar -czf "${OUT:-/tmp/out}/card.tar.gz" -C "$root" ./card.txt ./commit.txt
ls -l "${OUT:-/tmp/out}"
