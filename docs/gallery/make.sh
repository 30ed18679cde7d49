#!/usr/bin/env bash
# Remake the README gallery: run the README's CLI examples in a scratch folder and copy
# their pictures here. Usage: docs/gallery/make.sh (from a checkout after `make`).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
raypath="$(cd "$here/../.." && pwd)/.venv/bin/raypath"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
"$raypath" coverage street_canyon --tx=-60,0,8 --frequency 3.5GHz --height 1.5 --cell 2 \
    --max-reflections 3 --cell-average area --sub-samples 4 --out demo-out
"$raypath" coverage street_canyon --tx=-60,0,8 --tx 50,0,8 --cell 2 --max-reflections 2 \
    --out coverage-2tx
"$raypath" cir two_rooms --tx 2,2,1.5 --rx 8,2.5,1.5 --band 1GHz:6GHz --points 4096 \
    --pulse gaussian --max-transmissions 1 --out cir-out
"$raypath" radar radar_wall --step 0.05 --max-depth 3 --move person:0,0.05,0 --out radar-out
"$raypath" tunnel tunnel_straight_rect --frequency 900MHz --tx 5,0,1.5 \
    --rx-line 20,0,1.5:500,0,1.5:25 --max-reflections 20 --rays 100000 --cone 14 \
    --out tunnel-out
"$raypath" ir barry1993_a --paths 200000 --bounces 10 --seed 1 --out ir-out
cp demo-out/coverage.png coverage-2tx/best_server.png coverage-2tx/sinr.png cir-out/cir.png \
   radar-out/bscan.png radar-out/difference.png tunnel-out/tunnel.png ir-out/h.png "$here/"
echo "gallery remade in $here"
