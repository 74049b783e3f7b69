#!/usr/bin/env bash
# qforge against the whole numerical-truth corpus (issue 11): every filter in tests/data/corpus,
# every criterion, no exceptions; prints the README table and writes it, with one line per
# filter and every failure with its numbers, to target/corpus-report.md.
# Exit 0 only when every criterion holds. Takes long (README "Numerical truth: the corpus").
#   QFORGE_CORPUS_JOBS=N     filters run in parallel (default 1)
#   QFORGE_CORPUS_FILTER=s   only filters whose name contains s (a comma-separated list: any of them)
#   QFORGE_CORPUS_EVERY=k    a stratified sample: every k-th filter of the sorted list
#   QFORGE_CORPUS_REPORT=f   where the report goes
set -euo pipefail
cd "$(dirname "$0")/.."
report=${QFORGE_CORPUS_REPORT:-$PWD/target/corpus-report.md}
mkdir -p "$(dirname "$report")"
status=0
QFORGE_CORPUS_REPORT="$report" cargo test --release --test corpus -- --ignored full_corpus --nocapture || status=$?
echo "report: $report"
exit "$status"
