#!/usr/bin/env bash
# Runs the validation scenarios against AvaFrame's com1DFA and prints the table the README shows.
# Not part of `cargo test`: the first run installs AvaFrame into a virtual environment and runs
# com1DFA for each reference (minutes each); later runs reuse both.
#   assets/scenarios/validation/run.sh [--cpu] [CASE ...]     (cases: parabola helix)
set -euo pipefail
cd "$(dirname "$0")"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/bevy_avalanche/target}"
venv="${AVAFRAME_VENV:-$HOME/.cache/bevy_avalanche/avaframe-venv}"
backend=gpu
if [ "${1:-}" = "--cpu" ]; then backend=cpu; shift; fi
cases=("$@")
[ ${#cases[@]} -gt 0 ] || cases=(parabola helix)
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet avaframe==2.1
fi
cargo build --quiet -p avalanche-run
runs=()
for case in "${cases[@]}"; do
    [ -f "avaframe/$case/reference.json" ] || "$venv/bin/python" compare_avaframe.py reference "$case"
    out="avaframe/$case/$backend"
    flag=()
    [ "$backend" = cpu ] && flag=(--cpu)
    started=$(date +%s.%N)
    "$CARGO_TARGET_DIR/debug/avalanche-run" "$case.ron" --out "$out" --quiet "${flag[@]}"
    # The whole program's wall time (loading, running, writing), as com1DFA's is timed.
    awk "BEGIN { print $(date +%s.%N) - $started }" > "$out/process_wall_s"
    runs+=("$case:$out")
done
"$venv/bin/python" compare_avaframe.py table "${runs[@]}"
