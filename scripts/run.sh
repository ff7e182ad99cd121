#!/usr/bin/env bash
# The main job: set up (scripts/setup.sh, fast when nothing changed), then run the workcell
# launcher installed by colcon, passing every argument through:
#
#   bash scripts/run.sh [launcher arguments...]
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$REPO/scripts/setup.sh"
# shellcheck source=scripts/env.sh
source "$REPO/scripts/env.sh"

exe="$REPO/install/afm_ros/lib/afm_ros/workcell"
if [ ! -x "$exe" ]; then
  echo "run: error: $exe is missing: setup.py declares no 'workcell' executable, or the" \
    "colcon build did not install it" >&2
  exit 1
fi
# The entry script exists as soon as setup.py names it; the module it runs may not yet.
if ! "$REPO/.venv/bin/python" - "$REPO/setup.py" <<'PY'
import ast
import importlib.util
import sys

tree = ast.parse(open(sys.argv[1], encoding='utf-8').read())
table = next(ast.literal_eval(node.value) for node in tree.body
             if isinstance(node, ast.Assign)
             and any(getattr(t, 'id', None) == 'EXECUTABLES' for t in node.targets))
target = table['workcell']
module = target.split(':')[0]
try:
    found = importlib.util.find_spec(module) is not None
except ModuleNotFoundError:
    found = False
if not found:
    sys.exit(f'run: error: the workcell launcher is not written yet: the workcell '
             f'executable runs {target!r}, and module {module} does not exist')
PY
then
  exit 1
fi
echo "run: $exe $*" >&2
exec "$exe" "$@"
