#!/bin/bash
# Callgrind instructions (Ir) of one replay of bench/bench_wire.py's recording of one run's
# link calls: runs 1 and 3 replays of the same saved recording, prints (3-1)/2.
# usage: bench/ir_wire.sh TREE RECORDING    (make RECORDING once: bench_wire.py --save FILE)
TREE=${1:?tree}; REC=${2:?recording}
PY=${PY:-"$(cd "$(dirname "$0")/.." && pwd)/.venv/bin/python"}  # the project venv unless PY is set
BENCH=$(cd "$(dirname "$0")" && pwd)
ir() {
  out=$(mktemp /tmp/cgw.XXXXXX)
  (cd "$TREE" && PYTHONPATH="$TREE:$BENCH" valgrind --tool=callgrind --callgrind-out-file="$out" \
    "$PY" "$BENCH/bench_wire.py" --load "$REC" --repeat "$1" >/dev/null 2>&1)
  grep -m1 '^summary:\|^totals:' "$out" | awk '{print $2}'; rm -f "$out"
}
a=$(ir 1); b=$(ir 3)
echo "$TREE wire replay: $(( (b - a) / 2 )) instructions"
