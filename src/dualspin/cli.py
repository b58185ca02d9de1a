"""Command line: a thin layer over the library (contract in ``design.md``).

Bad input exits with status 2 and one line on stderr naming the key; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from .errors import DualSpinError

EXIT_BAD_INPUT = 2


def _clean(x):
    """JSON-safe copy: non-finite floats -> null, complex -> {re, im}."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, complex):
        return {"re": _clean(x.real), "im": _clean(x.imag)}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):  # numpy scalar
        return _clean(x.item())
    return x


def dumps(obj) -> str:
    """Strict JSON text of a result dictionary (``allow_nan=False``)."""
    return json.dumps(_clean(obj), indent=2, allow_nan=False)


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file, so no half-written file is left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cmd_analyze(args) -> int:
    from .analysis import analyze
    from .config import load
    from .textout import analysis_text

    d = load(args.config)
    a = analyze(d.vehicle, d.controller, d.name)
    print(dumps(a.to_dict()) if args.json else analysis_text(a))
    return 0


def cmd_reproduce(args) -> int:
    from .paper import reproduce

    rep = reproduce()
    if args.out:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise DualSpinError(f"--out {out}: exists and is not a directory")
        write_atomic(out / "table.md", rep.to_markdown())
        write_atomic(out / "table.json", dumps(rep.to_dict()) + "\n")
    print(dumps(rep.to_dict()) if args.json else rep.to_text())
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit status 2, no usage dump)."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(
        prog="dualspin",
        description="Despin-loop interaction with nutation and flexible modes "
                    "(Slafer & Marbach 1975): closed form and exact.")
    p.add_argument("--version", action="version", version=f"dualspin {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    a = sub.add_parser("analyze", help="nutation and flex-mode interaction, loop margins",
                       description="Analyse one design: closed forms (published, corrected), "
                                   "exact closed-loop roots, loop margins.")
    a.add_argument("config", metavar="CONFIG",
                   help="TOML configuration (or a packaged example name, e.g. paper_despin)")
    a.add_argument("--json", action="store_true", help="print the JSON object of design.md")
    a.set_defaults(func=cmd_analyze)

    r = sub.add_parser("reproduce", help="the paper's examples: table of paper vs computed",
                       description="Reproduce every number the paper publishes: paper, published "
                                   "formula, corrected formula, exact root.")
    r.add_argument("--out", metavar="DIR", help="also write table.md and table.json into DIR")
    r.add_argument("--json", action="store_true", help="print the table as JSON")
    r.set_defaults(func=cmd_reproduce)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except DualSpinError as e:
        print(f"dualspin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("dualspin: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug, not bad input: one line, traceback on request
        if os.environ.get("DUALSPIN_DEBUG"):
            raise
        print(f"dualspin: internal error: {type(e).__name__}: {e} "
              "(set DUALSPIN_DEBUG=1 for a traceback; please report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
