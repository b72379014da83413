#!/usr/bin/env bash
# One short GPU benchmark run for a lent machine (issues 10 and 19): installs nothing beyond the
# project itself (torch and the other dependencies must already be there), then writes
#   $OUT/bench-cuda.json        `gazelayer bench --device cuda --size 1440` (every case but time_to_target)
#   $OUT/runtime-cuda-1440.json the runtime's frame budget and the time from a new target to its first
#   $OUT/runtime-cuda-720.json  pattern and to a pattern within 1 dB of the converged one, per mode
#                               (benchmarks/bench_runtime.py --devices cuda, back 1440^2 / 720^2)
# OUT defaults to ./out. Extra arguments go to `gazelayer bench` (e.g. --repeats 3 --cases ...).
# RUNTIME_REPEAT (default 3) sets the runtime part's repeats.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-out}"
mkdir -p "$OUT"
python -m pip install --no-deps --no-build-isolation --quiet -e .
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device visible to torch'; print(torch.__version__, torch.cuda.get_device_name())"
# time_to_target runs in bench_runtime.py below (at both sizes), not twice
gazelayer bench --device cuda --size 1440 --json "$OUT/bench-cuda.json" \
  --cases focal_stack,perceive,ntf_iteration,panel_aligned,align,frame_varifocal,frame_panel_aligned,frame_layered "$@"
for size in 1440 720; do
  python benchmarks/bench_runtime.py --devices cuda --size "$size" --repeat "${RUNTIME_REPEAT:-3}" \
    --json "$OUT/runtime-cuda-$size.json"
done
