#!/usr/bin/env bash
# Issue 16, point 3: a whole default SHAC run (1,000 iterations) with 4,096 environments on the GPU, plant, QP
# layer (the Warp IPM), critic and environment state all on the device:
#
#   OUT=runs/bench/gpu_run bash benchmarks/gpu_shac_run.sh [KEY=VALUE ...]
#
# Stops at 530 s (one lent-GPU call is 600 s at most) and keeps what it has: the log, selected.pt/validated.pt and
# their JSON land in $OUT. Evaluate them on the CPU afterwards, e.g.
#   python training/evaluate.py --controller shac --checkpoint $OUT/selected.pt --penalty exact --mpc backend=warp
# No qpth on the lent machine: fallback none (an unconverged instance keeps the IPM's last iterate).
set -uo pipefail
OUT=${OUT:-runs/bench/gpu_run}
mkdir -p "$OUT"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
RUNS=/tmp/gpu_runs
timeout "${LIMIT_S:-530}" python training/shac.py --num-envs "${NUM_ENVS:-4096}" --name gpu4096 out_dir=$RUNS \
    env.device=cuda mpc.backend=warp mpc.fallback=none "$@" 2>&1 | tee "$OUT/log.txt"
ls -la "$RUNS/gpu4096" | tee -a "$OUT/log.txt"
for f in selected.pt selected.json validated.pt validated.json config.yaml; do
    cp "$RUNS/gpu4096/$f" "$OUT/" 2>/dev/null
done
