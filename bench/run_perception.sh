#!/usr/bin/env bash
# Perception speed and accuracy against Open3D's Poisson, on a small rendered collection.
# Needs: pip install numpy open3d (and apt-get install -y libusb-1.0-0).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p robocraft
bin=target/release/robocraft
out=${1:-bench-out/perception}
mkdir -p "$out"
[ -f "$out/data/episode_0000/episode.json" ] || $bin collect --episodes 1 --seed 99 --render --out "$out/data"
for t in 0005 0025 0060; do
  echo "frame $t, carving:";  $bin perceive "$out/data/episode_0000/frames/$t" --out "$out/p.npy" --json --png "$out/png_$t"
  echo "frame $t, Poisson:";  $bin perceive "$out/data/episode_0000/frames/$t" --out "$out/p.npy" --json --surface poisson
  echo "frame $t, Open3D:";   python3 bench/poisson_open3d.py "$out/png_$t/3_object_and_fingers.ply"
done
$bin perceive --data "$out/data"
$bin perceive --data "$out/data" --method patch
$bin eval-perception --data "$out/data"
