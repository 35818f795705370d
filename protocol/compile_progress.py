"""Progress lines while numba compiles a process's kernels (the first start of a checkout: about a minute).

    with CompileProgress("sitl"):
        ...warm-up calls...

prints to stderr, only when something is actually compiled (numba's cache misses; loading from the cache in
`__pycache__` prints nothing):

    [sitl] compiling kernels (first start only; cached in __pycache__ afterwards) ...
    [sitl] compiling kernels 3/12 ... (dynamics.derivatives, 14 s)
    [sitl] compiled 12 kernels in 41 s

The count is of this project's kernels (numba's own overloads, compiled along the way, are not counted); the
total is the number of numba dispatchers in the process's loaded modules of this project that hold no
compiled code yet, and grows when more are compiled than were found (a kernel in a module imported later).
numba's "numba:compile" event (numba.core.event) marks each compilation.
"""

from __future__ import annotations

import sys
import time

PACKAGES = ("protocol", "sitl", "flightstack")


def pending_dispatchers(packages: tuple[str, ...] = PACKAGES) -> int:
    """How many numba dispatchers of these packages' loaded modules have no compiled overload yet."""
    try:
        from numba.core.dispatcher import Dispatcher  # noqa: PLC0415
    except ImportError:
        return 0
    seen: set[int] = set()
    for name, mod in list(sys.modules.items()):
        if mod is None or name.split(".")[0] not in packages:
            continue
        for obj in list(vars(mod).values()):
            if isinstance(obj, Dispatcher) and id(obj) not in seen and not obj.overloads:
                seen.add(id(obj))
    return len(seen)


class CompileProgress:
    """A context manager that reports numba compilations on `stream` as "[tag] compiling kernels k/N ...".

    Nested compilations (a kernel's callees) count as their own steps; lines are at most one a second
    apart except the first and the last."""

    def __init__(self, tag: str, stream=None, total: int | None = None, min_interval_s: float = 1.0) -> None:
        self.tag = tag
        self.stream = stream if stream is not None else sys.stderr
        self.total = total
        self.min_interval_s = min_interval_s
        self.count = 0
        self._t0 = 0.0
        self._last_print = 0.0
        self._listener = None

    def _say(self, text: str) -> None:
        print(f"[{self.tag}] {text}", file=self.stream, flush=True)

    def _on_start(self, qualname: str) -> None:
        now = time.monotonic()
        if self.count == 0:
            self._t0 = now
            self._say("compiling kernels (first start only; cached in __pycache__ afterwards) ...")
        self.count += 1
        if self.total is None or self.count > self.total:
            self.total = max(self.count, self.total or 0)
        if now - self._last_print >= self.min_interval_s or self.count == 1:
            self._last_print = now
            self._say(f"compiling kernels {self.count}/{self.total} ... ({qualname}, {now - self._t0:.0f} s)")

    def __enter__(self) -> CompileProgress:
        try:
            from numba.core import event  # noqa: PLC0415
        except ImportError:
            return self
        if self.total is None:
            self.total = pending_dispatchers()
        progress = self

        class _Listener(event.Listener):
            def on_start(self, ev) -> None:
                disp = (ev.data or {}).get("dispatcher")
                py_func = getattr(disp, "py_func", None)
                mod = getattr(py_func, "__module__", "") or ""
                if mod.split(".")[0] not in PACKAGES:  # numba's own overloads, compiled along the way
                    return
                name = getattr(py_func, "__qualname__", None) or "kernel"
                progress._on_start(f"{mod.rsplit('.', 1)[-1]}.{name}")

            def on_end(self, ev) -> None:
                pass

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc) -> None:
        if self._listener is not None:
            from numba.core import event  # noqa: PLC0415

            event.unregister("numba:compile", self._listener)
            self._listener = None
        if self.count:
            self._say(f"compiled {self.count} kernels in {time.monotonic() - self._t0:.0f} s")
