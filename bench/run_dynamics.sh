#!/usr/bin/env bash
# A training step of the dynamics model against the PyTorch anchor at the same sizes, back to
# back on this machine (BENCHMARKS.md). Needs: pip install numpy scipy torch.
set -euo pipefail
cd "$(dirname "$0")/.."
ours=$(cargo bench -q -p robocraft-dynamics --bench train_step 2>/dev/null | grep '^{')
echo "$ours"
edges=$(python3 -c "import json,sys; print(round(json.loads(sys.argv[1])['edges_per_graph']))" "$ours")
theirs=$(MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=100000000000 MALLOC_TOP_PAD_=268435456 \
  python3 ../shared/anchors/gnn_torch.py --graph random --n-edges "$edges" --n-obj 300 --n-grip 82 \
  --pstep 2 --plan 10 --reps 7)
echo "$theirs"
python3 - "$ours" "$theirs" <<'PY'
import json, sys
a, b = json.loads(sys.argv[1]), json.loads(sys.argv[2])
pairs = [("forward_ms", "forward_ms"), ("fwd_bwd_adam_ms", "fwd_bwd_adam_ms"),
         ("emd_plus_chamfer_fwd_bwd_ms", "emd_plus_chamfer_fwd_bwd_ms"),
         ("direct_forward_ms", "forward_ms"), ("direct_fwd_bwd_adam_ms", "fwd_bwd_adam_ms")]
for ours, theirs in pairs:
    print(f"{ours}: ours {a[ours]:.1f} ms, PyTorch {theirs} {b[theirs]:.1f} ms, ratio {a[ours] / b[theirs]:.2f}")
PY
