"""The one numba cache-invalidation helper (protocol/jitcache.py): a kernel's cache is dropped when a constant
it froze changes in *another* file (numba alone keeps the stale value), and the sources it covers are the
transitive project imports of the kernel modules (protocol/ids.py, simlink, the codec modules included)."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import textwrap

from protocol import jitcache

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _run(tree: pathlib.Path, refresh: bool) -> str:
    env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{ROOT}")
    env.pop("NUMBA_DISABLE_JIT", None)
    code = "import pkg.kern as k; print(k.f())" if refresh else "import pkg.bare as k; print(k.f())"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                          timeout=120).stdout.strip()  # fmt: skip


def test_changing_a_frozen_constant_in_another_file_invalidates(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "consts.py").write_text("K = 1\n")
    body = textwrap.dedent("""
        from pkg.sub.consts import K
        from protocol.jitcache import njit, refresh_stale_caches


        @njit
        def f():
            return K
        """)
    (pkg / "kern.py").write_text(body + '\n\nrefresh_stale_caches(globals(), "kern")\n')
    (pkg / "bare.py").write_text(body)  # the same kernel without the helper: numba alone
    assert _run(tmp_path, True) == "1" and _run(tmp_path, False) == "1"  # compiled and cached
    (pkg / "sub" / "consts.py").write_text("K = 2\n")
    assert _run(tmp_path, True) == "2"  # the helper saw consts.py change
    assert _run(tmp_path, False) == "1"  # numba's own check did not: the stale value (why the helper exists)
    assert _run(tmp_path, True) == "2"  # and it is cached again


def test_the_kernels_cover_the_modules_whose_constants_they_freeze():
    lk = jitcache.kernel_sources(ROOT / "sitl" / "lockstep_kernel.py", ROOT)
    rel = {str(p.relative_to(ROOT)) for p in lk}
    for f in ("protocol/ids.py", "protocol/simlink.py", "protocol/codec.py", "protocol/fastcodec.py",
              "protocol/wirekernel.py", "protocol/syscalls.py", "protocol/frames.py", "protocol/geodetic.py",
              "sitl/_sensor_kernel.py", "sitl/dynamics.py", "sitl/state.py", "sitl/hil_messages.py",
              "sitl/wire.py"):  # fmt: skip
        assert f in rel, f
    fl = {str(p.relative_to(ROOT)) for p in jitcache.kernel_sources(ROOT / "flightstack" / "fast_loop.py", ROOT)}
    for f in ("protocol/ids.py", "flightstack/control/controller.py", "flightstack/control/records.py",
              "flightstack/step.py", "flightstack/estimator.py", "flightstack/scenarios.py",
              "protocol/fastcodec.py"):  # fmt: skip
        assert f in fl, f
    assert not any(f.startswith(("ground/", "tests/", ".venv")) for f in rel | fl)


def test_files_without_a_project_import_are_not_parsed_and_none_is_missed(tmp_path):
    """The text pre-check skips the parse only where no statement can import a project module: every form
    of import statement is still found, the generated dialect (no project import) gives none."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    for name in ("__init__", "a", "b", "c", "d", "e"):
        (pkg / f"{name}.py").write_text("")
    forms = {
        "import os, pkg.a\n": "a",
        "x = 1; from pkg import b\n": "b",
        "if True: import pkg.c\n": "c",
        "def f():\n    from pkg.d import K  # noqa\n": "d",
        "from \\\n    pkg.e import K\n": "e",
    }
    for k, (src, name) in enumerate(forms.items()):
        f = tmp_path / f"user{k}.py"
        f.write_text('"""Data from the pkg folder; import it."""\n' + src)
        assert pkg / f"{name}.py" in jitcache._imports(f, tmp_path), src
    none = tmp_path / "none.py"
    none.write_text('"""from the pkg folder, in words only"""\nimport os\nfrom math import pi\n')
    assert jitcache._imports(none, tmp_path) == ()
    assert jitcache._imports(ROOT / "protocol" / "generated" / "aerial_manipulator.py", ROOT) == ()
