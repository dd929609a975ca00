#!/usr/bin/env bash
# Benchmark suite: the main job on a fixed set of seeded scenes; a table, JSON and plots.
#
#   scripts/benchmark.sh [--quick] [--out DIR] [--previous DIR] [--timeout SECONDS] [--only NAME...]
#
#   scripts/benchmark.sh --stress N [--seed S] [--out DIR] [--timeout SECONDS] [--rejudge]   (stress set)
#
# See scripts/benchmark.py for what it measures. Exit 0 when every scene succeeds.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$ROOT/scripts/setup.sh" >&2 || { echo "benchmark.sh: setup failed (see above)" >&2; exit 1; }
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
exec python "$ROOT/scripts/benchmark.py" "$@"
