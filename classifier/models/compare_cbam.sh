#!/bin/sh
# Where should CBAM sit? Trains the default recipe once per placement (same data, seed and budget)
# and evaluates each on the held-out rendered set. Results: MODEL_CARD.md, "CBAM placement".
# Usage: sh classifier/models/compare_cbam.sh TRAIN_SET HELDOUT_SET OUT_DIR [EPOCHS [PLACES]]
set -e
train_set=$1; heldout=$2; out=$3; epochs=${4:-3}; places_list=${5:-none replace_se after_se stem head}
mkdir -p "$out"
for places in $places_list; do
    cullreplant train "$train_set" --out "$out/$places.pt" --variant s1 --resolution 64 --cbam "$places" \
        --epochs "$epochs" --seed 0 --no-progress
    cullreplant eval "$out/$places.pt" "$heldout" --out "$out/$places-eval" > "$out/$places-eval.txt"
    head -1 "$out/$places-eval.txt"
done
