"""The newcomer test: README.md's own runnable code blocks, executed in order against a fresh start, so that
the README cannot drift from what works.

A fenced block runs when its info string says so (GitHub shows the first word as the language and ignores
the rest):
    ```sh run setup        each later shell block starts with these lines (`source .venv/bin/activate`)
    ```sh run background   started and left running (start_sitl.sh); stopped, with all it started, at the end
    ```sh run              run with bash -e in the checkout; must exit 0
    ```python run          run with the environment's python (after the setup lines); must exit 0
Blocks without `run` are shown only (long missions, interactive tools). Between a background block and the
next, the test waits until the vehicle answers (what a newcomer does by reading the banner).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time

import pytest

from tests.system.procs import ROOT, env

pytestmark = pytest.mark.slow

FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```", re.S | re.M)


def runnable_blocks(text: str) -> list[tuple[set[str], str, str]]:
    """(flags, language, code) of README's blocks whose info string holds `run`, in order."""
    out = []
    for m in FENCE.finditer(text):
        words = m.group(1).split()
        if len(words) >= 2 and "run" in words[1:]:
            out.append((set(words[1:]), words[0], m.group(2)))
    return out


def test_readme_has_runnable_blocks():
    blocks = runnable_blocks((ROOT / "README.md").read_text())
    kinds = [("setup" in f, "background" in f, lang) for f, lang, _ in blocks]
    assert (True, False, "sh") in kinds and (False, True, "sh") in kinds and (False, False, "python") in kinds


def _wait_for_vehicle(setup: str, e: dict, bg: subprocess.Popen, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert bg.poll() is None, f"the background block exited with {bg.returncode}"
        r = subprocess.run(["bash", "-c", setup + "\nground --timeout 2 status"], cwd=ROOT, env=e,
                           capture_output=True, text=True, timeout=60)
        if r.returncode == 0:
            return
    pytest.fail("the vehicle did not answer after the background block")


def test_readme_blocks_in_order(tmp_path):
    blocks = runnable_blocks((ROOT / "README.md").read_text())
    e = env()
    e.pop("VIRTUAL_ENV", None)
    e["PATH"] = os.pathsep.join(p for p in e["PATH"].split(os.pathsep) if not p.startswith(str(ROOT / ".venv")))
    setup = ""
    background: list[subprocess.Popen] = []
    t0 = time.monotonic()
    try:
        for k, (flags, lang, code) in enumerate(blocks):
            if "setup" in flags:
                setup += code
                continue
            log = tmp_path / f"block{k}.txt"
            if "background" in flags:
                with open(log, "w") as out:
                    background.append(subprocess.Popen(["bash", "-ec", setup + code], cwd=ROOT, env=e, stdout=out,
                                                       stderr=subprocess.STDOUT, start_new_session=True))
                _wait_for_vehicle(setup, e, background[-1])
                continue
            if lang == "python":
                (tmp_path / f"block{k}.py").write_text(code)
                cmd = setup + f"\npython {tmp_path / f'block{k}.py'}"
            else:
                cmd = setup + code
            r = subprocess.run(["bash", "-ec", cmd], cwd=ROOT, env=e, capture_output=True, text=True, timeout=180)
            assert r.returncode == 0, f"README block {k} ({lang}):\n{code}\nexit {r.returncode}\n{r.stdout}\n{r.stderr}"
        print(f"README blocks ran in {time.monotonic() - t0:.0f} s wall")
    finally:
        for p in background:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)  # Ctrl-C, as the README says
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(5)
