#!/usr/bin/env bash
# One short GPU benchmark run for a lent machine (issues 10, 19 and 28): installs nothing beyond the
# project itself (torch and the other dependencies must already be there), then writes
#   $OUT/bench-cuda.json         `gazelayer bench --device cuda --size 1440`: every single-operation and
#                                frame case (perceive and perceive_eq1, ntf_iteration, the closed form
#                                prebuilt and as the planner pays it, warm and cold, ...), interleaved
#                                repeats with CPU time, spread and page faults per call
#   $OUT/quality-cuda-SIZE.json  `gazelayer bench --device cuda --size SIZE --cases time_to_quality`
#                                (the wall, two planes and shelf at 96 px and SIZE; QUALITY_SIZES,
#                                default "256 1440")
#   $OUT/runtime-cuda-1440.json  the runtime's frame budget and the time from a new target to its first
#   $OUT/runtime-cuda-720.json   pattern and to one within 1 dB of the converged, per mode
#                                (benchmarks/bench_runtime.py --devices cuda, back 1440^2 / 720^2)
# OUT defaults to ./out. Extra arguments go to the first `gazelayer bench` (e.g. --repeats 3 --cases ...).
# RUNTIME_REPEAT (default 3) sets the runtime part's repeats; SKIP_RUNTIME=1 leaves it out.
# No test depends on this script.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-out}"
mkdir -p "$OUT"
python -m pip install --no-deps --no-build-isolation --quiet -e .
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device visible to torch'; print(torch.__version__, torch.cuda.get_device_name())"
cat /proc/loadavg
# time_to_target runs in bench_runtime.py below (at both sizes), not twice
gazelayer bench --device cuda --size 1440 --json "$OUT/bench-cuda.json" \
  --cases focal_stack,perceive,perceive_eq1,ntf_iteration,panel_aligned,panel_aligned_planned,align,frame_varifocal,frame_panel_aligned,frame_layered "$@"
for size in ${QUALITY_SIZES:-256 1440}; do
  gazelayer bench --device cuda --size "$size" --cases time_to_quality --json "$OUT/quality-cuda-$size.json"
done
if [ "${SKIP_RUNTIME:-0}" != 1 ]; then
  for size in 1440 720; do
    python benchmarks/bench_runtime.py --devices cuda --size "$size" --repeat "${RUNTIME_REPEAT:-3}" \
      --json "$OUT/runtime-cuda-$size.json"
  done
fi
