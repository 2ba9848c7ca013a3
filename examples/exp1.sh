#!/usr/bin/env bash
# The paper's Experiment 1 on the simulated station: one HILS run, one self-propelled
# ("actual") run, and the rows of the paper's Table 2, printed and saved.
#
#   bash examples/exp1.sh [OUT_DIR]      (default runs/exp1-<UTC timestamp>)
#
# Needs `hilsplc` on PATH (the README's first command puts .venv/bin there).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/exp1-$(date -u +%Y%m%dT%H%M%SZ)}
hilsplc run stations/sim-exp1-hils.yaml --out "$out/hils"
hilsplc run stations/sim-exp1-actual.yaml --out "$out/actual"
echo
echo "Table 2 (simulated; paper: actual 1.56e-2 m/s, HILS 1.58e-2 m/s, error 5.39 %, force at dt 2.55 N / 25.02 N):"
hilsplc compare "$out/hils" "$out/actual" | tee "$out/table2.txt"
hilsplc compare "$out/hils" "$out/actual" --json > "$out/table2.json"
echo "recorded: $out/table2.txt, $out/table2.json, and both run directories"
