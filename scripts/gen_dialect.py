#!/usr/bin/env python3
"""Generate protocol/generated/aerial_manipulator.py from protocol/dialect/aerial_manipulator.xml.

The dialect includes common.xml (and through it standard.xml and minimal.xml) as shipped with the pinned
pymavlink; they are copied next to our XML in a temporary folder so mavgen resolves the includes.
Never edit the generated file by hand: run this script (tests/protocol/test_dialect.py checks that the
committed file equals a fresh generation).

    python scripts/gen_dialect.py [--out FILE]
    python scripts/gen_dialect.py --install [DIR]

`--install` also puts the generated module and the XML into the installed pymavlink's dialects/v20 folder
(or DIR), so that tools that load a dialect by name from disk find it in their own process:
`mavlogdump.py --dialect aerial_manipulator sim.tlog`, `mavproxy.py --dialect aerial_manipulator`.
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


def pymavlink_v20_dir() -> pathlib.Path:
    import pymavlink

    return pathlib.Path(pymavlink.__file__).parent / "dialects" / "v20"


def install(module: pathlib.Path, target: pathlib.Path | None = None) -> list[pathlib.Path]:
    """Copy the generated module and our XML into pymavlink's dialects/v20 folder (or target)."""
    target = target or pymavlink_v20_dir()
    written = []
    for src in (module, XML):
        dst = target / src.name
        shutil.copy(src, dst)
        written.append(dst)
    return written


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=pathlib.Path, default=OUT, help="output module path")
    ap.add_argument("--install", nargs="?", const="", default=None, metavar="DIR",
                    help="also install into pymavlink's dialects/v20 folder (or DIR) for mavlogdump/MAVProxy")
    ap.add_argument("--install-only", action="store_true",
                    help="install the committed module into pymavlink's dialects/v20 folder, no generation")
    args = ap.parse_args()
    if args.install_only:
        for path in install(OUT):
            print(f"installed {path}")
        return 0
    generate(args.out)
    print(f"wrote {args.out}")
    if args.install is not None:
        for path in install(args.out, pathlib.Path(args.install) if args.install else None):
            print(f"installed {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
