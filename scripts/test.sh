#!/usr/bin/env bash
# Run the whole test suite: set up (quick when already done), then pytest over test/.
# Extra arguments go to pytest, e.g.  ./scripts/test.sh -k interfaces -x
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

"$ROOT/scripts/setup.sh"

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"

rc=0
"$ROOT/.venv/bin/python" -m pytest test "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo 'test.sh: pytest collected no tests; counting that as a failure' >&2
    rc=1
fi
exit "$rc"
