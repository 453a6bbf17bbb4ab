#!/usr/bin/env bash
# The rigger's workflow of the README, end to end on RiggedFigure (Khronos sample), into OUTDIR (default
# /tmp/psd-workflow): pick a joint, add an axis, pose and export, sculpt (a script stands in for the artist), add
# the example, render SSD | PSD. Writes OUTDIR/knee.png, the picture in the README (docs/images/workflow.png).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-/tmp/psd-workflow}
mkdir -p "$out"
psd=.venv/bin/psd
py=.venv/bin/python
cp assets/samples/RiggedFigure/glTF-Binary/RiggedFigure.glb "$out/figure.glb"
rig="$out/figure.glb"

"$psd" joints "$rig" | grep leg_joint_L                      # 1. pick the joint: leg_joint_L_2, the left knee
"$psd" render "$rig" --joint leg_joint_L_2=-100,0,0 --out "$out/bend.png"  # which local axis bends it, which way
"$psd" axis add "$rig" knee_L --joint leg_joint_L_2 --rotation-axis -1,0,0 --min 0 --max 120  # 2. an axis
"$psd" pose "$rig" --pose knee_L=100 --obj "$out/knee_100.obj"  # 3. pose and export the mesh to sculpt on
"$py" tools/stand_in_artist.py "$out/knee_100.obj" "$out/knee_100_sculpt.obj" \
  --at 0.08,0.33,0.08 --radius 0.05 --push 0,-0.02,0.06       # 4. the artist rounds the knee cap
"$psd" example add "$rig" knee_100 --pose knee_L=100 --sculpt "$out/knee_100_sculpt.obj"   # 5. the example
"$psd" render "$rig" --pose knee_L=100 --compare ssd --label --size 960x540 --camera 60,10,1.3 --heatmap \
  --target 0.05,0.45,0.0 --out "$out/knee.png"               # 6. SSD | PSD at the pose
"$psd" mirror "$rig"                                           # 7. knee_R and knee_100_mirrored
"$psd" info "$rig" | sed -n '/pose space/,/warnings/p'
