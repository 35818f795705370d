"""Shared test set-up: make scripts/ importable (closed loop, benchmarks), let every process the tests start
read its modules from byte code, and compile numba's kernels once before the first test that needs them.

Byte code: where PYTHONDONTWRITEBYTECODE is set (this machine's environment sets it), no Python process
writes a .pyc, so every process a test starts (simulator, flight stack, ground CLI, campaign worker: a few
hundred in the suite) compiles the generated dialect module (1.8 MB of source) from scratch on import: 1-2 s
each on an idle machine, 8 s under load. The session compiles the project's sources once (`compileall`
writes .pyc whatever that variable says; up to date it only compares time stamps) and lifts the variable
for the processes it starts, so they write what is still missing. The .pyc files go to `__pycache__`, beside
numba's cache, and are ignored by git.

Kernels: on a fresh checkout numba compiles every kernel on first use (minutes under load), and the first
test to start the processes would pay it inside its own timeouts, several processes compiling the same
kernels at once (a campaign's two workers and their two process pairs: six). When the session holds a test
that starts processes, `warm_kernels` first runs both processes once for a few steps (each compiles its
kernels before its link opens, the two in parallel), then the in-process closed loop and the log analysis
(scripts/campaign_runner.py's warm-up). With the cache warm this costs a few seconds. Under pytest-xdist the
first worker to get the lock warms up, the others wait for it (`_warm_once`).

Workers (scripts/test.sh): with AM_TEST_ISOLATION=netns each pytest-xdist worker is in a network namespace of
its own, so tests that use the processes' fixed ports can run side by side. Otherwise (AM_TEST_ISOLATION=group,
or xdist started by hand) every test in PROCESS_DIRS and PROCESS_FILES joins the xdist group "processes" and
they run one after another in one worker (`--dist loadgroup`), the others beside them.
"""

from __future__ import annotations

import compileall
import fcntl
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
for p in (ROOT, ROOT / "scripts"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

PACKAGES = ("protocol", "sitl", "flightstack", "ground", "scripts", "tests")
# test folders whose tests start the simulator or the flight stack as processes (or a campaign's workers)
PROCESS_DIRS = ("campaign", "gcs", "ground", "robustness", "system", "view")
# test files elsewhere that bind an instance's fixed ports themselves (the sim link's TCP port)
PROCESS_FILES = (
    "flightstack/test_fast_loop.py",
    "flightstack/test_fs_sim_link_fast.py",
    "sitl/test_sitl_lockstep_kernel.py",
    "sitl/test_sitl_sensor_profiles.py",
)
WARM_INSTANCE = 199  # ports 4759, 14999, 14779, 18769: no test uses them
WARM_TIMEOUT_S = 1800.0  # a cold compile on a loaded 2-core machine


def compile_sources(root: pathlib.Path = ROOT) -> bool:
    """Write the .pyc of every project source that lacks an up-to-date one; True when all compiled."""
    return all(compileall.compile_dir(str(root / name), quiet=2, workers=1) for name in PACKAGES)


def warm_kernels(root: pathlib.Path = ROOT, timeout_s: float = WARM_TIMEOUT_S) -> tuple[bool, str]:
    """Compile (or load from numba's cache) the kernels of both processes and of the in-process runs.
    Returns (ok, the tail of the output); a failure is the tests' to report, not this function's."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join((str(root), str(root / "scripts"), env.get("PYTHONPATH", "")))
    with tempfile.TemporaryDirectory(prefix="warm-kernels-") as d:
        steps = [
            ["bash", str(root / "scripts" / "start_sitl.sh"), "--instance", str(WARM_INSTANCE), "--speed", "0",
             "--scenario", "paper-sim3", "--duration", "0.05", "--headless", "--log-dir", str(pathlib.Path(d) / "run")],
            [sys.executable, "-c", "import campaign_runner; campaign_runner.warm_up()"],
        ]  # fmt: skip
        for args in steps:
            try:
                r = subprocess.run(args, cwd=root, env=env, capture_output=True, text=True, timeout=timeout_s,
                                   stdin=subprocess.DEVNULL)  # fmt: skip
            except subprocess.TimeoutExpired:
                return False, f"{args[:3]} did not finish in {timeout_s:.0f} s"
            except OSError as exc:
                return False, f"{args[:3]} could not start: {exc}"
            if r.returncode != 0:
                return False, (r.stdout + r.stderr)[-3000:]
    return True, ""


def pytest_configure(config) -> None:
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    sys.dont_write_bytecode = False
    if not hasattr(config, "workerinput"):  # once per session, not in each pytest-xdist worker
        compile_sources()
        # the workers' warm-up lock and stamp (_warm_once), removed with the session
        os.environ["AM_TEST_WARM_DIR"] = config._am_warm_dir = tempfile.mkdtemp(prefix="am-tests-warm-")


def pytest_unconfigure(config) -> None:
    d = getattr(config, "_am_warm_dir", None)
    if d is not None:
        shutil.rmtree(d, ignore_errors=True)


def _test_relpath(item) -> pathlib.PurePath | None:
    path = pathlib.Path(item.path).resolve()
    tests = ROOT / "tests"
    return path.relative_to(tests) if path.is_relative_to(tests) else None


def is_process_test(item) -> bool:
    """Whether the test starts the processes or binds an instance's fixed ports (PROCESS_DIRS, PROCESS_FILES)."""
    rel = _test_relpath(item)
    return rel is not None and (rel.parts[0] in PROCESS_DIRS or rel.as_posix() in PROCESS_FILES)


def pytest_collection_modifyitems(config, items) -> None:
    if not hasattr(config, "workerinput") or os.environ.get("AM_TEST_ISOLATION") == "netns":
        return
    import pytest

    for item in items:  # no namespace per worker: the tests of the processes share one worker
        if is_process_test(item):
            item.add_marker(pytest.mark.xdist_group("processes"))


def _warm_once(config, tr) -> None:
    """warm_kernels once per session: in each xdist worker the first one to take the lock does it."""
    if not hasattr(config, "workerinput"):
        ok, tail = warm_kernels()
    else:
        d = pathlib.Path(os.environ.get("AM_TEST_WARM_DIR") or tempfile.gettempdir())
        stamp = d / f"warm-{config.workerinput['testrunuid']}"
        with open(d / f"warm-{config.workerinput['testrunuid']}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # the others wait here until the first has warmed up
            if stamp.exists():
                return
            ok, tail = warm_kernels()
            stamp.write_text("ok" if ok else tail)
    if not ok and tr is not None:
        tr.write_line(f"warning: the kernel warm-up failed (the tests will say why):\n{tail}", yellow=True)


def pytest_collection_finish(session) -> None:
    if session.config.option.collectonly or not any(is_process_test(item) for item in session.items):
        return
    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None and not hasattr(session.config, "workerinput"):
        tr.write_line("numba kernels: compiling (first run of a checkout) or loading from the cache ...")
    _warm_once(session.config, tr)
