#!/bin/sh
# The selection of the robust preset (docs/results/robust.md): one `study compare` per shared
# dataset over the same configurations, then the prototypes of the candidates that are not
# parameters, the time benchmark, then the summary page. Run from the repository root; the datasets are read from
# ../shared/datasets, the synthetic route is drawn by `seqslam-rs demo`.
set -e
D=../shared/datasets
N=$D/nordland-trimmed
C=$D/corridor
V=$D/dashcam-solidwhiteright/solidWhiteRight.mp4
R=docs/results
S=${TMPDIR:-/tmp}/seqslam-robust-synthetic
set -- --config paper --config "q_window 10=paper,q_window=10" \
    --config "q_window 20=paper,q_window=20" --config "ds_min 5=paper,ds_min=5" \
    --config "ds 15=paper,ds=15" --config "ds 15 ds_min 8=paper,ds=15,ds_min=8" \
    --config "ds 20 ds_min 10=paper,ds=20,ds_min=10" \
    --config "r_window 20=paper,r_window=20" --config "P 4=paper,patch_size=4" \
    --config robust --config "robust ds 15=robust,ds=15,ds_min=8"

python -m seqslam_rs study compare --reference $N/summer --query $N/winter --out $R/robust-nordland \
    --tolerance 2 --large-error 5 --name "Nordland summer->winter" --no-progress "$@"
python -m seqslam_rs study compare --reference $C/ref --query $C/query --truth $C/ground_truth.csv \
    --out $R/robust-corridor --size 64x48 --large-error 2 --name "Corridor" --no-progress "$@"
python -m seqslam_rs study compare --reference "$V" --out $R/robust-dashcam-night40ms --every 2 \
    --effects-size 320x180 --query-sim "dark:exposure=0.000003,gain=83333" --tolerance 2 \
    --large-error 5 --name "dash-cam day->night 40 ms (simulated)" --no-progress "$@"
python -m seqslam_rs study compare --reference "$V" --out $R/robust-dashcam-night200ms --every 2 \
    --effects-size 320x180 --query-sim "long:ms=200+dark:exposure=0.000015,gain=16667" \
    --tolerance 2 --large-error 5 --name "dash-cam day->night 200 ms (simulated)" --no-progress "$@"
python -m seqslam_rs demo --out "$S" --overwrite --quiet
python -m seqslam_rs study compare --reference "$S/frames/reference" --query "$S/frames/query" \
    --truth "$S/ground_truth.csv" --out $R/robust-synthetic --tolerance 2 --large-error 5 \
    --name "synthetic route (seqslam-rs demo, seed 0)" --no-progress "$@"
python docs/results/robust_prototypes.py --out $R/robust-prototypes.json --synthetic "$S"
python benches/robust.py
python docs/results/robust_table.py
