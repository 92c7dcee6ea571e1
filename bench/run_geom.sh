#!/usr/bin/env bash
# Speed of robocraft-geom against the Python references, measured back to back on this machine.
# Needs: pip install numpy scipy pot open3d (and apt-get install -y libusb-1.0-0 for open3d).
# Usage: bash bench/run_geom.sh [ANCHORS_DIR]   (default ../shared/anchors)
# Writes bench-out/{anchor_emd.jsonl,anchor_open3d.json,rust.jsonl} and prints the ratio table.
set -euo pipefail
cd "$(dirname "$0")/.."
anchors="$(cd "${1:-../shared/anchors}" && pwd)"
out="$PWD/bench-out"
mkdir -p "$out"
python3 bench/export_inputs.py "$anchors" "$out/inputs" >/dev/null
cargo bench -p robocraft-geom --bench geom --no-run 2>/dev/null
# The anchors write nothing into their folder with --no-save; Open3D runs with 2 threads.
python3 "$anchors/emd_chamfer.py" --no-save --n 300,1000 > "$out/anchor_emd.jsonl"
python3 "$anchors/pointcloud_open3d.py" --threads 2 > "$out/anchor_open3d.json"
cargo bench -q -p robocraft-geom --bench geom -- "$out/inputs" > "$out/rust.jsonl"
python3 bench/ratios.py "$out"
