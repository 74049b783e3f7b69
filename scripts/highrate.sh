#!/usr/bin/env bash
# The high-rate table of README ("The high-rate path: delta-operator realizations"):
# `qforge design` of every spec in tests/data/highrate (and examples/h2_fusion_k1k2.toml,
# the 0.5 MSPS row) with and without the delta-operator realizations (`--no-delta`), one
# row each: realization chosen, DSP blocks, state bits (total and widest state), whether
# every stimulus met the budget, CPU seconds. Not part of CI (the 10 MSPS notch alone takes
# minutes). Usage: bash scripts/highrate.sh [OUT_DIR]   (default target/highrate)
# QFORGE=path uses that binary instead of building target/release/qforge; SPECS="a.toml b.toml"
# runs only those specs.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/highrate}
mkdir -p "$out"
if [ -z "${QFORGE:-}" ]; then
  cargo build --release --bin qforge
fi
q=${QFORGE:-target/release/qforge}
if [ -n "${SPECS:-}" ]; then
  read -r -a specs <<< "$SPECS"
else
  specs=(examples/h2_fusion_k1k2.toml tests/data/highrate/*.toml)
fi
printf '| spec | delta forms | realization | DSP blocks | state bits (widest) | budget met | CPU s |\n|---|---|---|---|---|---|---|\n'
for spec in "${specs[@]}"; do
  n=$(basename "$spec" .toml)
  for mode in with without; do
    flag=(); [ "$mode" = without ] && flag=(--no-delta)
    dir="$out/$n-$mode"
    t0=$(date +%s.%N)
    set +e
    /usr/bin/time -f %U -o "$dir.cpu" "$q" design "$spec" --out "$dir" --quiet --jobs 1 "${flag[@]}" > "$dir.log" 2>&1
    rc=$?
    set -e
    python3 - "$dir" "$mode" "$n" "$rc" "$(tail -1 "$dir.cpu")" <<'PY'
import json, sys
d, mode, n, rc, cpu = sys.argv[1:]
try:
    r = json.load(open(d + "/report.json"))
except OSError:
    print(f"| {n} | {mode} | (no design, exit {rc}) | | | no | {cpu} |")
    sys.exit(0)
w = [int(s["format"].split(".")[0][1:]) for s in r["states"]]
met = "yes" if rc == "0" and r["verified"] and not r["violations"] else "no"
print(f"| {n} | {mode} | {r['realization']} | {r['cost']['dsp_blocks']} | "
      f"{r['cost']['state_bits']} ({max(w) if w else 0}) | {met} | {cpu} |")
PY
  done
done
