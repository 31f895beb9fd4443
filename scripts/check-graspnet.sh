#!/usr/bin/env bash
# Checks the GraspNet-1Billion layout both ways against the real graspnetAPI 1.2.11:
#  (i)  a dataset written by an independent Python writer (scripts/graspnet/write_replica.py)
#       is read by the Rust dumper (graspnet_dump) and by graspnetAPI, and both must match
#       the writer's expected.json;
#  (ii) a dataset written by the Rust generator (make_dataset) is read by graspnetAPI and
#       by the Rust dumper, scenes of all three test splits.
#  (iii) on that dataset, grasp dumps of four detectors (bench_ap) are scored by graspnetAPI's
#       eval_grasp (scripts/graspnet/eval_check.py) and by TOG's evaluator: scene-level APs
#       within 0.5 points; oracle AP >= 80, random <= 5, oracle > antipodal > random.
# Creates .venv-graspnet (TOG_GRASPNET_VENV overrides) when graspnetAPI does not import.
# --replica-only skips cargo and the Rust side: it checks the replica with graspnetAPI and
# the Python reference dumper only (scripts/graspnet/reference_dump.py).
set -euo pipefail
cd "$(dirname "$0")/.."

replica_only=0
for arg in "$@"; do
  case "$arg" in
    --replica-only) replica_only=1 ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "check-graspnet.sh: unknown argument $arg" >&2; exit 2 ;;
  esac
done

venv="${TOG_GRASPNET_VENV:-.venv-graspnet}"
if ! "$venv/bin/python" -c "import graspnetAPI" >/dev/null 2>&1; then
  echo "setting up $venv (graspnetapi 1.2.11, python/requirements-graspnet.txt)" >&2
  # open3d needs libusb at import time. (No grep -q: with pipefail its early exit would
  # make ldconfig die of SIGPIPE and look like a miss.)
  if ! ldconfig -p 2>/dev/null | grep libusb-1.0 >/dev/null; then
    if [ "$(id -u)" = 0 ]; then
      apt-get update -qq && apt-get install -y -qq libusb-1.0-0 libgomp1
    else
      echo "warning: libusb-1.0 not found and not root; open3d may fail to import" >&2
    fi
  fi
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps graspnetapi==1.2.11
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-graspnet.txt
  "$venv/bin/python" -c "import graspnetAPI" >/dev/null 2>&1 || {
    echo "check-graspnet.sh: graspnetAPI still does not import from $venv:" >&2
    "$venv/bin/python" -c "import graspnetAPI" >&2
    exit 1
  }
fi
py="$venv/bin/python"

T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT

if [ "$replica_only" = 1 ]; then
  "$py" scripts/graspnet/write_replica.py --out "$T/replica"
  "$py" scripts/graspnet/check.py --root "$T/replica" --dump none --split test_seen \
    --scenes 100 --anns 0,1 --expected "$T/replica/expected.json"
  "$py" scripts/graspnet/check.py --root "$T/replica" --dump scripts/graspnet/reference_dump.py \
    --split test_seen --scenes 100 --anns 0,1 --expected "$T/replica/expected.json"
  exit 0
fi

cargo build --release --example make_dataset --example graspnet_dump --example bench_ap
bin="${CARGO_TARGET_DIR:-target}/release/examples"
dump="$bin/graspnet_dump"

echo "== (i) Rust reader on the Python-written replica" >&2
"$py" scripts/graspnet/write_replica.py --out "$T/replica"
"$py" scripts/graspnet/check.py --root "$T/replica" --dump "$dump" --split test_seen \
  --scenes 100 --anns 0,1 --expected "$T/replica/expected.json"

# Runs "$@" in the background, its output to $T/$name.log; `finish` waits for every job
# started so and prints their logs in order, failing if any of them failed.
jobs_started=()
start() {
  local name=$1
  shift
  ("$@") >"$T/$name.log" 2>&1 &
  jobs_started+=("$name:$!")
}
finish() {
  local failed=0 job
  for job in "${jobs_started[@]}"; do
    wait "${job#*:}" || { failed=1; echo "check-graspnet.sh: ${job%%:*} failed" >&2; }
    cat "$T/${job%%:*}.log"
  done
  jobs_started=()
  return "$failed"
}

echo "== (ii) graspnetAPI and the Rust reader on the Rust-written dataset" >&2
# only the scenes the checks read (100, 101, 130, 160), by two writers at once: a scene
# depends on the seed and its id only, and writers share a root as --shard's do
start make-seen "$bin/make_dataset" --out "$T/ours" --splits test_seen \
  --scenes-per-split 2 --views 4 --seed 3
start make-similar-novel "$bin/make_dataset" --out "$T/ours" --splits test_similar,test_novel \
  --scenes-per-split 1 --views 4 --seed 3
finish
"$py" scripts/graspnet/check.py --root "$T/ours" --dump "$dump" --split test_seen \
  --scenes 100,101 --anns 0,1,2,3
"$py" scripts/graspnet/check.py --root "$T/ours" --dump "$dump" --split custom \
  --scenes 130,160 --anns 0

echo "== (iii) the evaluator: graspnetAPI's eval_grasp and TOG's on the same grasp dumps" >&2
# one scene per test split (100, 130, 160), 4 views each; scene-level APs must agree within
# 0.5 points per split, and the target-oriented APs must order as the sanity checks demand
check_detector() {
  local det=$1
  "$bin/bench_ap" --data "$T/ours" --detector "$det" --split all --max-scenes 1 \
    --dump "$T/dump-$det" --per-image "$T/ap-$det.jsonl" --json | tee "$T/table-$det.txt" \
    || return 1
  "$py" scripts/graspnet/eval_check.py --root "$T/ours" --dump "$T/dump-$det" \
    --per-image "$T/ap-$det.jsonl" --tol 0.5 || return 1
}
check_others() {
  local det
  for det in oracle random target-antipodal; do check_detector "$det" || return 1; done
}
# two streams on two cores: scene-antipodal (the slowest) beside the other three
start scene-antipodal check_detector scene-antipodal
start others check_others
finish
for det in oracle random target-antipodal scene-antipodal; do
  grep '"split":"mean"' "$T/table-$det.txt" >> "$T/summary.jsonl"
done
"$py" - "$T/summary.jsonl" <<'EOF'
import json, sys
ap = {r["detector"]: r["ap"] for r in map(json.loads, open(sys.argv[1]))}
print("target-oriented AP (mean of splits):", {k: round(v, 2) for k, v in ap.items()})
assert ap["oracle"] >= 80, f"oracle AP {ap['oracle']:.2f} < 80"
assert ap["random"] <= 5, f"random AP {ap['random']:.2f} > 5"
for d in ("target-antipodal", "scene-antipodal"):
    assert ap["oracle"] > ap[d] > ap["random"], f"order oracle > {d} > random fails: {ap}"
EOF
