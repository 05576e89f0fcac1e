#!/usr/bin/env bash
# The README's main job (`make demo`): runs every stage that exists on sample_data/ and writes
# to demo_output/. Each stage appends its step below; keep each step short.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
OUT=demo_output
mkdir -p "$OUT"

# 1. Data engine: one synthetic tree in its orchard, the capture view and 4 trajectory frames
#    (600x960 portrait ZED X Mini frames), with the exact ground truth.
"$PYTHON" -m datr_tools synth --trees 1 --seed 2024 --frames 5 --scale 0.5 --out "$OUT/synth" --overwrite
TREE=$(ls -d "$OUT"/synth/r2s_2024_0000)
echo "[demo] synthetic tree:     $TREE  (tree.ply, skeleton.json, traits.json, manifest.json)"
echo "[demo] frames:             $TREE/frames  (rgb_, depth_ [uint16 mm], labels_, camera_, cloud_ XXXX)"
"$PYTHON" -c "import json,sys; t=json.load(open(sys.argv[1])); print('[demo] ground truth:      ', {k: round(t[k], 3) if isinstance(t[k], float) else t[k] for k in ('trunk_diameter_cm', 'branch_count', 'tree_height_m')})" "$TREE/traits.json"

# 2. Background removal: the synthetic capture view, and DATR's real frame (RGBA + ZED cloud).
"$PYTHON" -m datr_tools mask --synth-tree "$TREE" --frame 0 --out "$OUT/mask/synth"
"$PYTHON" -m datr_tools mask --rgb sample_data/field_tree/color/frame_00001.png \
    --cloud sample_data/field_tree/point/frame_00001.ply --out "$OUT/mask/field"
echo "[demo] masks:              $OUT/mask/{synth,field}  (mask.png, masked RGB, colourised depth, partial clouds, mask.json)"

# 3. Single-view reconstruction: MM-Recon (shipped CPU checkpoint) completes the real DATR frame; two
#    samples give the per-point and per-trait uncertainty.
"$PYTHON" -m datr_tools reconstruct sample_data/field_tree --out "$OUT/recon" --method mm-recon --samples 2 \
    --uncertainty-out "$OUT/recon/uncertainty"
echo "[demo] reconstruction:     $OUT/recon/<tree_id>/ (reconstruction.ply, reconstruction_mesh.ply); uncertainty in $OUT/recon/uncertainty/"

# Traits: the real DATR field cloud (millimetres, camera frame) and the synthetic tree's mesh
#    into one spreadsheet, with each tree's digital twin (QSM mesh, skeleton JSON/PLY).
"$PYTHON" -m datr_tools traits sample_data/field_tree/point/frame_00001.ply --units mm --tree-id field_frame_00001 \
    --out "$OUT/traits.xlsx" --export "$OUT/twins"
"$PYTHON" -m datr_tools traits "$TREE/tree.ply" --units m --tree-id r2s_2024_0000 --out "$OUT/traits.xlsx" --export "$OUT/twins"
echo "[demo] traits:             $OUT/traits.xlsx  (sheets trees, branches, variables, run); twins in $OUT/twins/"

# The whole pipeline (datr run): masking -> reconstruction (mm-recon, the default) -> scale -> traits on the real
#    DATR frame, the bundled synthetic trees and the one made above; a spreadsheet with a status column,
#    and per tree the reconstruction, QSM twin and a one-page figure (summary.png).
"$PYTHON" -m datr_tools run sample_data/field_tree sample_data/synth/r2s_4_0000 sample_data/synth/r2s_4_0001 \
    sample_data/synth/r2s_4_0002 "$TREE" --out "$OUT/run"
echo "[demo] pipeline:           $OUT/run/traits.xlsx (+ traits.csv); per tree $OUT/run/<tree_id>/ (reconstruction.ply, qsm/, summary.png)"
