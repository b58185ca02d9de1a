"""Writing results: strict JSON, atomic files, streamed CSV.

Nothing is ever left half-written: files are written to a temporary file in
the target folder and renamed into place when complete.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file, so no half-written file is left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def fmt_cell(v) -> str:
    """A table cell: booleans as 1/0, numbers to ten significant digits."""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    return f"{v:.10g}"


def part_path(path: Path) -> Path:
    """The hidden sibling a file is written to before it is renamed into place (keeps the suffix,
    so the format is still known from it)."""
    path = Path(path)
    return path.with_name(f".{path.name}.part{path.suffix}")


def save_figure(fig, path, commit: bool = True) -> Path:
    """Write a matplotlib figure atomically: to :func:`part_path`, then renamed to ``path``
    (``commit=False`` leaves it at the returned part path, for the caller to rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = part_path(path)
    try:
        fig.savefig(part, dpi=120)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    if commit:
        os.replace(part, path)
    return part


class CsvSink:
    """Streams column chunks (sweep points, time histories) into a CSV file written atomically
    (temp file, renamed at the end)."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self.tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp")
        self.f = os.fdopen(fd, "w", encoding="utf-8")
        self.header = None

    def write(self, values: dict, cols: dict) -> None:
        data = {**values, **cols}
        if self.header is None:
            self.header = list(data)
            self.f.write(",".join(self.header) + "\n")
        arrs = [np.asarray(data[k]) for k in self.header]
        fmt = ",".join("%d" if a.dtype == bool or a.dtype.kind in "iu" else "%.10g" for a in arrs)
        rows = zip(*[a.astype(int).tolist() if a.dtype == bool else a.tolist() for a in arrs])
        self.f.write("\n".join(fmt % r for r in rows) + "\n")

    def commit(self) -> None:
        self.f.close()
        os.chmod(self.tmp, 0o666 & ~_umask())
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.f.close()
        Path(self.tmp).unlink(missing_ok=True)
