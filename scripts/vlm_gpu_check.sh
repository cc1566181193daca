#!/usr/bin/env bash
# The VLM trainer's GPU paths on a tiny checkpoint: bf16-mixed and bf16 on one GPU, then DDP over every GPU
# the machine has (NCCL). CPU runs of the same paths are tests/vlm/test_vlm_distributed.py; this is the part
# that needs CUDA. Usage: scripts/vlm_gpu_check.sh TINY_CKPT DATASET OUT
#   TINY_CKPT: afsp vlm tiny --out DIR      DATASET: afsp dataset build --frames 8 --width 112 --height 84 --out DIR
# Prints one JSON summary per run and exits non-zero on the first failure.
set -euo pipefail
tiny=$1 data=$2 out=$3
afsp=(python3 -m afsp.cli.main)
gpus=$(python3 -c "import torch; print(torch.cuda.device_count())")
[[ $gpus -ge 1 ]] || { echo "vlm_gpu_check: no CUDA device visible" >&2; exit 2; }
mkdir -p "$out"
common=(vlm train --model "$tiny" --data "$data" --stage both --epochs 1 --batch-size 2 --lr 1e-3 --json)
for precision in bf16-mixed bf16; do
    "${afsp[@]}" "${common[@]}" --device cuda --precision "$precision" --out "$out/run-$precision" \
        > "$out/$precision.json"
    echo "$precision: $(python3 -c "import json,sys; s=json.load(open(sys.argv[1])); \
print(s['precision'], s['world_size'], [h['train_loss'] for st in s['stages'] for h in st['history']])" \
        "$out/$precision.json")"
done
python3 -m torch.distributed.run --standalone --nproc-per-node "$gpus" -m afsp.cli.main "${common[@]}" \
    --out "$out/run-ddp" > "$out/ddp.json"
echo "torchrun x$gpus: $(python3 -c "import json,sys; s=json.load(open(sys.argv[1])); \
print(s['precision'], s['world_size'])" "$out/ddp.json")"
"${afsp[@]}" vlm eval --model "$out/run-ddp/best" --data "$data" --split all --json > "$out/eval.json"
echo "eval on the GPU: ok"
