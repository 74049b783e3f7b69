#!/bin/sh
# Designs every numerics case with the given qforge binary; one line per case:
# exit code, realization, DSP blocks, words, CPU seconds (user+sys), first error line.
# Usage: design_all.sh QFORGE OUTDIR [case ...]
exe=$1; out=$2; shift 2
here=$(dirname "$0")
[ $# -eq 0 ] && set -- $(cd "$here" && ls *.toml | sed 's/.toml$//')
mkdir -p "$out"
for c in "$@"; do
  /usr/bin/time -f "%U %S" -o "$out/$c.time" timeout 1800 "$exe" design "$here/$c.toml" --out "$out/$c" --quiet > "$out/$c.log" 2>&1
  rc=$?
  t=$(tail -1 "$out/$c.time" | awk "{printf \"%.1f\", \$1+\$2}")
  if [ -f "$out/$c/report.json" ]; then
    info=$(python3 -c "import json,sys; r=json.load(open('$out/$c/report.json')); c=r.get('cost',{}); print(r.get('realization'), 'dsp', c.get('dsp_blocks'), 'mults', c.get('multipliers'), 'max_word', max((n['format']['word'] if isinstance(n.get('format'),dict) else 0) for n in r.get('analysis',{}).get('nodes',[{}])) if r.get('analysis') else '')" 2>/dev/null)
  else
    info=$(grep -m1 -i "error" "$out/$c.log" | cut -c1-200)
  fi
  echo "$c rc=$rc cpu=${t}s $info"
done
