#!/usr/bin/env bash
# Speed of robocraft-sim against the Taichi MLS-MPM anchor, measured back to back on this machine.
# Needs: pip install numpy taichi
# Usage: bash bench/run_sim.sh [ANCHORS_DIR]   (default ../shared/anchors)
# Writes bench-out/{anchor_mpm.jsonl,rust_mpm.jsonl} and prints the ratio.
set -euo pipefail
cd "$(dirname "$0")/.."
anchors="$(cd "${1:-../shared/anchors}" && pwd)"
out="$PWD/bench-out"
mkdir -p "$out"
cargo bench -p robocraft-sim --bench mpm --no-run 2>/dev/null
python3 "$anchors/mpm_taichi.py" --n 20000 --dtype f32 --threads 2 2>/dev/null | grep '^{' > "$out/anchor_mpm.jsonl"
cargo bench -q -p robocraft-sim --bench mpm -- 20000 12000 > "$out/rust_mpm.jsonl"
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
ref = [json.loads(l) for l in open(f"{out}/anchor_mpm.jsonl")][0]
ours = [json.loads(l) for l in open(f"{out}/rust_mpm.jsonl")]
print(f"Taichi CPU ({ref['threads']} threads, f32): {ref['n_particles']} particles, "
      f"{ref['particle_updates_per_s']/1e6:.2f} M particle-updates/s")
for r in ours:
    print(f"robocraft-sim ({r['threads']} threads): {r['n_particles']} particles, "
          f"{r['particle_updates_per_s']/1e6:.2f} M particle-updates/s "
          f"(x{r['particle_updates_per_s']/ref['particle_updates_per_s']:.2f} Taichi), "
          f"one grip {r['grip_wall_s']:.2f} s ({r['substeps']} substeps)")
PY
