"""ground.campaign imports neither the simulator nor the flight stack (design.md 4): the runs that need both
are in scripts/campaign_runner.py, which the worker loads by name."""

from __future__ import annotations

import ast
import pathlib

PKG = pathlib.Path(__file__).resolve().parent.parent.parent / "ground" / "campaign"


def test_no_sitl_or_flightstack_imports():
    for f in sorted(PKG.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                assert n.split(".")[0] not in ("sitl", "flightstack"), f"{f.name} imports {n}"
