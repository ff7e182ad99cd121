#!/usr/bin/env bash
# Run the test suite: set up (scripts/setup.sh, fast when nothing changed), then pytest with
# the venv's Python from the repo root. Arguments go to pytest; with none it runs test/
# (testpaths in pyproject.toml):
#
#   bash scripts/test.sh                  everything
#   bash scripts/test.sh -m 'not ros'     skip the tests that start ROS processes
#   bash scripts/test.sh test/test_lint.py -x
#
# Exits with pytest's code; "no tests collected" (pytest's 5) is reported as a failure.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$REPO/scripts/setup.sh"
# shellcheck source=scripts/env.sh
source "$REPO/scripts/env.sh"
cd "$REPO"

rc=0
"$REPO/.venv/bin/python" -m pytest "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
  echo "test: error: pytest collected no tests (exit code 5); counted as a failure" >&2
fi
exit "$rc"
