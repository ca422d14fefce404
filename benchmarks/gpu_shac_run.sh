#!/usr/bin/env bash
# The whole default SHAC run (1,000 iterations) with 4,096 environments on the GPU, plant, QP layer, critic and
# environment state all on the device, from Table 1's Koopman-SI model, on the real training prices:
#
#   OUT=runs/bench/gpu_run WARP_CSTR_PRICE_FILE=... bash benchmarks/gpu_shac_run.sh [KEY=VALUE ...]
#
# Stops at $LIMIT_S (default 540 s; one lent-GPU call is 600 s at most) and keeps what it has: the log, the
# checkpoint, selected.pt/validated.pt and their JSON land in $OUT (a second call with RESUME=1 and the checkpoint
# carried back goes on from it; FROM=results/gpu_shac_4096 RESUME=1 resumes from the committed copy of a run, e.g. on a
# fresh machine: the checkpoint holds CUDA tensors, so resume it on a GPU). Evaluate them on the CPU afterwards, with
# the margins of Table 1, e.g.
#   python training/evaluate.py --controller shac --checkpoint $OUT/selected.pt --penalty exact \
#       --mpc backend=warp backoff_c=0.05 backoff_S=0.05
# No qpth on the lent machine: fallback none (an unconverged instance keeps the IPM's last iterate).
set -uo pipefail
OUT=${OUT:-runs/bench/gpu_run}
mkdir -p "$OUT"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
RUNS=/tmp/gpu_runs
INIT=${INIT:-results/table1/init_models/6f6de124e4b912f65d6db6f77200997fe4f2eb7d5a5a82d0bd086ba26402249b.pt}
NAME=gpu${NUM_ENVS:-4096}
if [ -n "${FROM:-}" ] && [ ! -f "$RUNS/$NAME/checkpoint.pt" ]; then mkdir -p "$RUNS/$NAME" && cp -r "$FROM"/. "$RUNS/$NAME/"; fi
if [ -n "${RESUME:-}" ]; then ARGS=(--resume "$RUNS/$NAME"); else
    ARGS=(--num-envs "${NUM_ENVS:-4096}" --name "$NAME" out_dir=$RUNS init_model="$INIT" env.device=cuda
          mpc.fallback=none); fi
t0=$SECONDS
timeout "${LIMIT_S:-540}" python training/shac.py "${ARGS[@]}" "$@" 2>&1 | tee "$OUT/log.txt"
echo "shac.py: rc ${PIPESTATUS[0]} after $((SECONDS - t0)) s" | tee -a "$OUT/log.txt"
ls -la "$RUNS/$NAME" | tee -a "$OUT/log.txt"
for f in selected.pt selected.json validated.pt validated.json config.yaml checkpoint.pt; do
    cp "$RUNS/$NAME/$f" "$OUT/" 2>/dev/null
done
cp -r "$RUNS/$NAME"/events* "$OUT/" 2>/dev/null
true
