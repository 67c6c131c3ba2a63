#!/bin/sh
# The test command of bench/mutation.sh's mutmut runs: PYTHON -B -m pytest ARGS...
#
# mutmut 2 counts only exit code 1 as "the tests failed": a mutant that breaks the import (pytest
# exits 2, errors while collecting) would count as surviving. Any failure is a kill.
# The tests run in this process (exec, pytest.main), not below a shell: on a timeout mutmut kills
# the process it started, and a shell killed there would leave its pytest running, holding the
# terminal mutmut reads until it ends (a mutant that loops forever would stop the whole run).
py=$1
[ "$2 $3 $4" = "-B -m pytest" ] || { echo "mutation_runner.sh: expected PYTHON -B -m pytest ARGS..." >&2; exit 2; }
shift 4
exec "$py" -B -c 'import sys, pytest; sys.exit(1 if pytest.main(sys.argv[1:]) else 0)' "$@"
