#!/bin/bash
# Does Table 1's FORGE and FM rows, dataset build included, fit one session on this machine?
#
#     bash benchmarks/one_session.sh [LOG [FORGE-BENCHMARK OPTIONS...]]   (default outputs/one_session.log), then
#     python benchmarks/one_session.py --log LOG
#
# Options after LOG are appended to the benchmark command (argparse: the last one given wins), e.g. the page's
# table timed into its own files, so that the committed table, page and figure are left as they are:
#     bash benchmarks/one_session.sh outputs/one_session_8000.log --results-dir outputs/one_session_8000 \
#         --docs outputs/one_session_8000/benchmark.md --figure outputs/one_session_8000/benchmark.png
# or at another budget (4000 steps, the page's until 2026-12-24: --steps 4000 --save-freq 1000 and the same three).
#
# Runs the two commands at the top of docs/benchmark.md, verbatim, from the repository root (a fresh
# clone: no dataset, no runs under outputs/benchmark), stamping the wall clock before and after each into
# LOG. The benchmark rewrites benchmarks/results/benchmark_main.json, docs/benchmark.md and its figure,
# as the page's command does; benchmarks/one_session.py then sets the timings beside the committed rates.
# Both commands resume after a kill, but the stamps then span the restarts: time a run that was not killed.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
LOG="${1:-outputs/one_session.log}"
shift $(( $# > 0 ? 1 : 0 ))
mkdir -p "$(dirname "$LOG")"
stamp() { echo "$1 $(date -u +%FT%TZ) $(date +%s)" >> "$LOG"; }
: > "$LOG"
echo "machine $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)" >> "$LOG"
echo "options $*" >> "$LOG"
stamp "START build"
forge-build-sim --tools all --settings 1,2,3 --episodes 10 --image-size 64 --root data/toolhit64 --repo-id local/toolhit64
stamp "END build rc=$?"
forge-benchmark --dataset data/toolhit64 --out outputs/benchmark --table main --methods forge,fm \
    --steps 8000 --seeds 1000,1001,1002 --episodes-per-setting 30 --save-freq 2000 \
    --validate-episodes 10 --results-dir benchmarks/results --docs docs/benchmark.md --figure docs/figures/benchmark.png "$@"
stamp "END benchmark rc=$?"
