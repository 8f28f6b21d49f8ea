#!/usr/bin/env bash
# Run the whole test suite: set up (quick when already done), then pytest over test/.
# Extra arguments go to pytest, e.g.  ./scripts/test.sh -k interfaces -x
# The test modules run in VIBROBOT_TEST_WORKERS processes (default 2, one per core of
# this machine; 0 = in this process), each module whole in one of them (--dist
# loadfile: a module's node processes and its ROS_DOMAIN_ID stay together), in the order
# test/conftest.py collects them (modules that run nodes first; --no-loadscope-reorder:
# pytest-xdist would otherwise start with the modules of most tests and end with the
# long modules of few tests, e.g. a whole demo in three tests, running alone).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

"$ROOT/scripts/setup.sh"

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh"

WORKERS="${VIBROBOT_TEST_WORKERS:-2}"
PARALLEL=()
if [ "$WORKERS" != 0 ]; then
    PARALLEL=(-n "$WORKERS" --dist loadfile --no-loadscope-reorder)
fi
rc=0
"$ROOT/.venv/bin/python" -m pytest test "${PARALLEL[@]}" "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo 'test.sh: pytest collected no tests; counting that as a failure' >&2
    rc=1
fi
exit "$rc"
