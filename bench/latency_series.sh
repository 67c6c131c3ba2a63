#!/bin/sh
# The latency figure of issue 17 with its spread, for a quiet machine: 5 runs of 30 s of
# `gazelink bench latency` (about 4 minutes), results in bench/results/latency/series/.
# Extra arguments go to bench/latency_series.py (e.g. --runs 3, or --compare NAME="ARGS").
cd "$(dirname "$0")/.." && exec .venv/bin/python bench/latency_series.py "$@"
