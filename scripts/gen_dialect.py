#!/usr/bin/env python3
"""Generate protocol/generated/aerial_manipulator.py from protocol/dialect/aerial_manipulator.xml.

The dialect includes common.xml (and through it standard.xml and minimal.xml) as shipped with the pinned
pymavlink; they are copied next to our XML in a temporary folder so mavgen resolves the includes.
Never edit the generated file by hand: run this script (tests/protocol/test_dialect.py checks that the
committed file equals a fresh generation).

    python scripts/gen_dialect.py [--out FILE]
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
XML = ROOT / "protocol" / "dialect" / "aerial_manipulator.xml"
OUT = ROOT / "protocol" / "generated" / "aerial_manipulator.py"


def generate(out_path: pathlib.Path) -> None:
    """Run mavgen (Python3, MAVLink 2) on our dialect and write the module to out_path."""
    import pymavlink
    from pymavlink.generator import mavgen

    v20 = pathlib.Path(pymavlink.__file__).parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = pathlib.Path(tmp)
        for name in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(v20 / name, tmpdir / name)
        shutil.copy(XML, tmpdir / XML.name)
        opts = mavgen.Opts(
            output=str(tmpdir / "aerial_manipulator.py"),
            language="Python3",
            wire_protocol="2.0",
            validate=True,
        )
        if not mavgen.mavgen(opts, [str(tmpdir / XML.name)]):
            raise SystemExit("mavgen failed")
        text = (tmpdir / "aerial_manipulator.py").read_text()
    # mavgen embeds the temporary path of the XML in a comment; make the output reproducible.
    text = text.replace(str(tmpdir) + "/", "protocol/dialect/")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=pathlib.Path, default=OUT, help="output module path")
    args = ap.parse_args()
    generate(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
