#!/usr/bin/env bash
# Per-node overhead of the Slurm executor against the local executor, measured in one run:
# the same graph of N trivial exec nodes (each writes one small file; N = 100 by default, in
# 10 independent chains of 10) built from an empty store by each executor, three times each,
# interleaved. Prints each time, the medians, and (slurm − local) / N per node.
#
# Needs a Slurm cluster that sees this folder (e.g. `bash .ci/slurm-up` as root) and a release
# build (`cargo build --release`). Usage: benches/slurm_overhead.sh [N]
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-100}
bin=$PWD/target/release/gra-repro
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/recipes/scales"
echo "steps = 1" > "$work/recipes/scales/mini.toml"
recipe=$work/recipes/bench.toml
: > "$recipe"
for i in $(seq 0 $((n - 1))); do
  if (( i % 10 == 0 )); then input=""; else input="in = { x = \"n$((i - 1)).result\" }"; fi
  printf '[node.n%d]\nop = "exec"\n%s\nargv = ["sh", "-c", "echo %d > {out.result}"]\noutputs = { result = "r.txt" }\n\n' \
    "$i" "$input" "$i" >> "$recipe"
done
time_run() { # executor, store → seconds
  local start end
  start=$(date +%s.%N)
  "$bin" --quiet --store "$2" run "$recipe" --executor "$1" --poll-interval 0.2 > /dev/null
  end=$(date +%s.%N)
  echo "$end - $start" | bc -l
}
declare -a local_times slurm_times
for round in 1 2 3; do
  local_times+=("$(time_run local "$work/store-local-$round")")
  slurm_times+=("$(time_run slurm "$work/store-slurm-$round")")
  echo "round $round: local ${local_times[-1]} s, slurm ${slurm_times[-1]} s"
done
median() { printf '%s\n' "$@" | sort -g | sed -n 2p; }
l=$(median "${local_times[@]}")
s=$(median "${slurm_times[@]}")
printf 'median of 3, %d nodes: local %.2f s, slurm %.2f s; slurm / local = %.1f; overhead %.3f s per node\n' \
  "$n" "$l" "$s" "$(echo "$s / $l" | bc -l)" "$(echo "($s - $l) / $n" | bc -l)"
