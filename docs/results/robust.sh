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
set -- --variant paper --variant "q_window 10=paper,q_window=10" \
    --variant "q_window 20=paper,q_window=20" --variant "ds_min 5=paper,ds_min=5" \
    --variant "ds 15=paper,ds=15" --variant "ds 15 ds_min 8=paper,ds=15,ds_min=8" \
    --variant "ds 20 ds_min 10=paper,ds=20,ds_min=10" \
    --variant "r_window 20=paper,r_window=20" --variant "P 4=paper,patch_size=4" \
    --variant robust --variant "robust ds 15=robust,ds=15,ds_min=8"

python -m seqslam_rs study compare $N/summer $N/winter --out $R/robust-nordland \
    --tolerance 2 --large-error 5 --name "Nordland summer->winter" --quiet "$@"
python -m seqslam_rs study compare $C/ref $C/query --gt $C/ground_truth.csv \
    --out $R/robust-corridor --size 64x48 --tolerance 0 --large-error 2 --name "Corridor" --quiet "$@"
python -m seqslam_rs study compare "$V" --out $R/robust-dashcam-night40ms --every 2 \
    --effects-size 320x180 --query-sim "dark:exposure=0.000003,gain=83333" --tolerance 2 \
    --large-error 5 --name "dash-cam day->night 40 ms (simulated)" --quiet "$@"
python -m seqslam_rs study compare "$V" --out $R/robust-dashcam-night200ms --every 2 \
    --effects-size 320x180 --query-sim "long:ms=200+dark:exposure=0.000015,gain=16667" \
    --tolerance 2 --large-error 5 --name "dash-cam day->night 200 ms (simulated)" --quiet "$@"
python -m seqslam_rs demo --out "$S" --overwrite --quiet
python -m seqslam_rs study compare "$S/frames/reference" "$S/frames/query" \
    --gt "$S/ground_truth.csv" --out $R/robust-synthetic --tolerance 2 --large-error 5 \
    --name "synthetic route (seqslam-rs demo, seed 0)" --quiet "$@"
python docs/results/robust_prototypes.py --out $R/robust-prototypes.json --synthetic "$S"
python benches/robust.py
python docs/results/robust_table.py
