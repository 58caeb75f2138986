#!/usr/bin/env bash
# The newcomer's main job: simulate the park world (unless the bag is already there), replay it
# through the pipeline offline, print the report summary. Outputs: out/park/{outputs.mcap,
# report.json, *.png}. Deterministic: the same bag and report every time.
# 240 s = two laps of the park loop: the report trains on the first half of the samples (lap 1)
# and scores predictions on the cells driven later (lap 2), so every terrain is in both.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p slipmap
bin=target/release/slipmap
bag=bags/park
if [ ! -f "$bag/metadata.yaml" ]; then
  "$bin" sim --world config/worlds/park.yaml --seconds 240 --seed 1 \
    --encoding rgb8 --width 320 --height 240 --out "$bag"
fi
"$bin" bag info "$bag"
rm -rf out/park
"$bin" replay "$bag" --params config/slipmap.yaml --out out/park
echo "report: out/park/report.json; plots: out/park/*.png"
