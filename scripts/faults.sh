#!/usr/bin/env bash
# The fault suite (issue 15): the main job once per injected fault, a table of how each run ended.
#   scripts/faults.sh [--cases a,b] [--scene FILE] [--out DIR] [--domain ID] [--timeout S] [--fuzz-count N]
# See scripts/faults.py for the cases. On demand (minutes per case), not part of scripts/test.sh.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$ROOT/scripts/setup.sh" >&2 || { echo "faults.sh: setup failed (see above)" >&2; exit 1; }
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
exec python "$ROOT/scripts/faults.py" "$@"
