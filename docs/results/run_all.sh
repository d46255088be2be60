#!/bin/sh
# Regenerates every report under docs/results/ (run from the repository root; the
# datasets are read from ../shared/datasets). Each report.md also records its own command.
# Corridor's ground truth lists every correct reference of a query, so its runs count
# matches with --tolerance 0 (VPR-Bench's convention) instead of the default 2 frames.
set -e
D=../shared/datasets
N=$D/nordland-trimmed
C=$D/corridor
V=$D/dashcam-solidwhiteright/solidWhiteRight.mp4
R=docs/results

# Study 1: blur (dense 25 fps dash-cam video). The clip lasts 8.8 s, too short for the
# paper's protocol (the reference at 1 frame/s, ds = 50): a custom one, as its report says.
python -m seqslam_rs study blur "$V" --out $R/blur-dashcam --exposures-ms 40 200 400 1000 2000 \
    --every 2 --set ds=10 --tolerance 2 --large-error 15 --name "dash-cam solidWhiteRight"

# Studies 2-4: day/night, real and simulated
python -m seqslam_rs study daynight $N/summer $N/winter --out $R/daynight-nordland \
    --tolerance 2 --large-error 5 --name "Nordland summer->winter" \
    --condition "winter=real" \
    --condition "winter, simulated dusk=dark:exposure=0.05,gain=4" \
    --condition "winter, simulated night=dark:exposure=0.01,gain=20" \
    --condition "summer, simulated night=src:$N/summer+dark:exposure=0.01,gain=20"
python -m seqslam_rs study daynight "$V" --out $R/daynight-dashcam \
    --every 2 --effects-size 320x180 --tolerance 2 --large-error 5 \
    --name "dash-cam day->simulated night" \
    --condition "night, 40 ms=dark:exposure=0.000003,gain=83333" \
    --condition "night, 200 ms=long:ms=200+dark:exposure=0.000015,gain=16667" \
    --condition "night, 400 ms=long:ms=400+dark:exposure=0.00003,gain=8333" \
    --condition "night, 1000 ms=long:ms=1000+dark:exposure=0.000075,gain=3333" \
    --condition "night, 2000 ms=long:ms=2000+dark:exposure=0.00015,gain=1667"
python -m seqslam_rs study daynight $C/ref $C/query --gt $C/ground_truth.csv \
    --out $R/daynight-corridor --size 64x48 --tolerance 0 --large-error 2 --name "Corridor" \
    --condition "query=real" \
    --condition "query, simulated dark=dark:exposure=0.02,gain=12"

# Frame-matching analysis (Section V.E)
python -m seqslam_rs study ranks $N/summer $N/winter --out $R/ranks-nordland \
    --name "Nordland summer->winter"
python -m seqslam_rs study ranks $C/ref $C/query --gt $C/ground_truth.csv \
    --out $R/ranks-corridor --size 64x48 --tolerance 0 --name "Corridor"
python -m seqslam_rs study ranks "$V" --out $R/ranks-dashcam-night40ms --every 2 \
    --effects-size 320x180 --query-sim "dark:exposure=0.000003,gain=83333" \
    --name "dash-cam day->night 40 ms (simulated)"
python -m seqslam_rs study ranks "$V" --out $R/ranks-dashcam-night200ms --every 2 \
    --effects-size 320x180 --query-sim "long:ms=200+dark:exposure=0.000015,gain=16667" \
    --name "dash-cam day->night 200 ms (simulated)"

# Parameter sweeps (Nordland)
for spec in "ds:2 5 10 20 40" "patch_size:2 4 8 16 32" "r_window:2 4 10 20 40" \
            "size:8x4 16x8 32x16 48x24 64x32"; do
    param=${spec%%:*}
    # shellcheck disable=SC2086
    python -m seqslam_rs study sweep $N/summer $N/winter \
        --out $R/sweep-nordland-$param --param $param --values ${spec#*:} \
        --tolerance 2 --large-error 5 --name "Nordland summer->winter"
done

# Presets and parameter sets
python -m seqslam_rs study compare $N/summer $N/winter --out $R/compare-nordland \
    --tolerance 2 --large-error 5 --name "Nordland summer->winter" \
    --variant paper --variant openseqslam --variant "centred=paper,window=centred" \
    --variant "ds 20=paper,ds=20" --variant "float32=paper,template_dtype=float32"
python -m seqslam_rs study compare $C/ref $C/query --gt $C/ground_truth.csv \
    --out $R/compare-corridor --size 64x48 --tolerance 0 --large-error 2 --name "Corridor" \
    --variant paper --variant openseqslam --variant "P 4=paper,patch_size=4" \
    --variant "R_window 40=paper,r_window=40"
# The robust preset's selection on every shared dataset (docs/results/robust.md)
sh docs/results/robust.sh
python docs/results/make_index.py
