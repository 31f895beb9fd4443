#!/usr/bin/env bash
# The paper's Table 1 for every baseline on one dataset, with graspnetAPI's agreement:
#   scripts/bench-table1.sh DATA OUT [detector ...]
# runs bench_ap --split all --json --dump --per-image per detector (default: oracle random
# target-antipodal scene-antipodal contact-graspnet; the last needs scripts/setup-cgn.sh),
# scores each dump with graspnetAPI (scripts/graspnet/eval_check.py, .venv-graspnet made by
# scripts/check-graspnet.sh) and writes OUT/table1.{md,svg} (scripts/table1.py).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { sed -n '2,7p' "$0"; exit 2; }
data="$1"; out="$2"; shift 2
dets=("$@")
[ ${#dets[@]} -gt 0 ] || dets=(oracle random target-antipodal scene-antipodal contact-graspnet)
py="${TOG_GRASPNET_VENV:-.venv-graspnet}/bin/python"
mkdir -p "$out"
cargo build --release --example bench_ap
bin="${CARGO_TARGET_DIR:-target}/release/examples/bench_ap"
runs=()
for det in "${dets[@]}"; do
  echo "== $det" >&2
  "$bin" --data "$data" --detector "$det" --split all --json --dump "$out/dump-$det" \
    --per-image "$out/images-$det.jsonl" | tee "$out/run-$det.txt"
  "$py" scripts/graspnet/eval_check.py --root "$data" --dump "$out/dump-$det" \
    --per-image "$out/images-$det.jsonl" --json > "$out/agreement-$det.txt" || true
  tail -n 5 "$out/agreement-$det.txt"
  runs+=("$out/run-$det.txt")
done
python3 scripts/table1.py --out "$out/table1" "${runs[@]}"
