#!/usr/bin/env bash
# Run the test suite: creates or reuses .venv, installs the project, runs ruff and pytest.
# Extra arguments go to pytest (e.g. scripts/test.sh -k physics).
# The session compiles the project's byte code and numba's kernels once before its first test that starts
# the processes (tests/conftest.py says why).
# Workers: the tests run in AM_TEST_WORKERS pytest-xdist workers (default: one more than the CPUs this process
# may use, at most 4: most tests of the processes wait on wall time, so a third worker on 2 CPUs pays). Where this user may create network namespaces (root, with unshare and ip), each
# worker runs in a namespace of its own (scripts/netns_python.sh) and the tests spread freely over the
# workers; elsewhere every test that starts processes or binds their fixed ports runs in one worker
# (tests/conftest.py, group "processes") and the others beside it. AM_TEST_WORKERS=1, or a -n / --tx /
# -p no:xdist of your own in the arguments, runs as you say.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
source "$ROOT/scripts/_venv.sh"
cd "$ROOT"
unset PYTHONDONTWRITEBYTECODE  # every process the tests start writes the byte code it lacks
echo "[test] ruff check" >&2
ruff check --quiet .
# Tests marked flaky (known intermittent failures, each with its reason) are left out of the default run;
# `scripts/test.sh -m flaky` runs just them, `scripts/test.sh -m ""` runs everything.
workers=${AM_TEST_WORKERS:-$(python -c 'import os; print(min(4, len(os.sched_getaffinity(0)) + 1))')}
dist=()
case " $* " in
  *" -n "*|*" -n="*|*" --numprocesses"*|*" --tx"*|*"no:xdist"*|*" --pdb"*) workers=1 ;;
esac
if [ "$workers" -gt 1 ]; then
  if unshare --net -- sh -c 'ip link set lo up' >/dev/null 2>&1; then
    export AM_TEST_PYTHON="$ROOT/.venv/bin/python" AM_TEST_ISOLATION=netns
    dist=(--tx "${workers}*popen//python=$ROOT/scripts/netns_python.sh" --dist worksteal)
    echo "[test] $workers workers, each in a network namespace of its own" >&2
  else
    export AM_TEST_ISOLATION=group
    dist=(-n "$workers" --dist loadgroup)
    echo "[test] $workers workers; the tests of the processes in one of them (no network namespaces here)" >&2
  fi
fi
exec python -m pytest -q -m "not flaky" "${dist[@]}" "$@"
