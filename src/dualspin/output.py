"""Writing results: strict JSON, atomic files, streamed CSV, figures.

Every file the program writes goes through this module (one output layer):

* A regular file (or a new one) is written to a temporary file created with
  ``O_EXCL`` under an unpredictable name (:func:`tempfile.mkstemp`) in the
  target's own folder, and renamed over the target when complete: nothing is
  ever left half-written, and a planted file or symlink beside the target is
  never followed.
* A target that exists and is not a regular file (a device such as
  ``/dev/null`` or ``/dev/full``, a FIFO) is written directly and never
  replaced: ``os.replace`` would swap the device node for a regular file.
* A target that is a symlink is followed: the file it points to is written
  (atomically, in that file's folder) and the link itself is left as it is.
* :func:`check_target` validates a target before any computation (folder
  exists or can be created and is writable, the path is not a folder, the
  format is known), so a bad output fails fast with one line naming its option.
* Several outputs of one command commit together (:func:`commit_all`): each is
  completed (flushed, closed) before any of them is renamed into place.

Write errors (``ENOSPC`` on ``/dev/full``, ``EACCES``, ...) become a
:class:`~dualspin.errors.DualSpinError` naming the option: one line, exit 2.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import shutil
import stat
import tempfile
from pathlib import Path

import numpy as np

from .errors import DualSpinError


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


def _write_error(path, option, e: OSError, what: str = "cannot write") -> DualSpinError:
    reason = e.strerror or str(e)
    return DualSpinError(f"{path}: {what}: {reason}", option)


def _resolve(path) -> Path:
    """The file actually written: symlinks followed (a dangling link: the file it names)."""
    return Path(os.path.realpath(Path(path)))


def _is_special(p: Path) -> bool:
    """An existing target that is not a regular file (device, FIFO, socket): written in place."""
    try:
        return not stat.S_ISREG(os.stat(p).st_mode) and not stat.S_ISDIR(os.stat(p).st_mode)
    except OSError:
        return False


def image_format(path) -> str:
    """The image format of ``path`` from its extension (``png``, ``svg``, ``pdf``, ...)."""
    return Path(path).suffix[1:].lower()


def check_image_format(path, option: str | None = "--plot") -> str:
    """``F`` must end in an image format matplotlib writes; returns the format."""
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = image_format(path)
    if fmt not in FigureCanvasBase.get_supported_filetypes():
        raise DualSpinError(f"{path}: unknown image format {fmt!r}; end the file name in .png, .svg or .pdf",
                            option)
    return fmt


def check_target(path, option: str | None = None, image: bool = False) -> Path:
    """Validate an output file before any computation; returns the (resolved) file to write.

    Fails with one line naming ``option`` when the path is empty or a folder, its folder cannot be
    created or written, or (``image``) the extension is not an image format. The folder is created
    when missing (as the writers do)."""
    text = os.fspath(path)
    if not text:
        raise DualSpinError("empty file name", option)
    if image:
        check_image_format(path, option)
    real = _resolve(path)
    if text.endswith(os.sep) or real.is_dir():
        raise DualSpinError(f"{path} is a directory", option)
    if _is_special(real):
        if not os.access(real, os.W_OK):
            raise DualSpinError(f"{path}: cannot write: permission denied", option)
        return real
    if os.path.islink(path) and not real.parent.is_dir():   # a dangling link creates no folders
        raise DualSpinError(f"{path}: a symlink to {real}, whose folder does not exist", option)
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _write_error(path, option, e, "cannot create its folder") from None
    if not real.parent.is_dir():
        raise DualSpinError(f"{path}: {real.parent} is not a directory", option)
    try:  # the real test of writability (root passes os.access on read-only or virtual file systems)
        fd, probe = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name}.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise _write_error(path, option, e, f"cannot write in {real.parent}") from None
    return real


class OutputFile:
    """One file being written: a temporary sibling of a regular target (renamed over it by
    :meth:`commit`), or a device/FIFO target itself. ``f`` is the open file object."""

    def __init__(self, path, option: str | None = None, binary: bool = False):
        self.path = Path(path)            # as given, for messages
        self.option = option
        self.target = _resolve(path)
        self.direct = _is_special(self.target)
        self.tmp: str | None = None
        self.f = None
        mode = "wb" if binary else "w"
        kw = {} if binary else {"encoding": "utf-8", "newline": ""}
        try:
            if self.direct:
                self.f = open(self.target, mode, **kw)
            else:
                if self.target.is_dir():
                    raise IsADirectoryError(21, "Is a directory")
                self.target.parent.mkdir(parents=True, exist_ok=True)
                fd, self.tmp = tempfile.mkstemp(dir=self.target.parent, prefix=f".{self.target.name}.",
                                                suffix=".tmp")
                self.f = os.fdopen(fd, mode, **kw)
        except OSError as e:
            self.abort()
            raise _write_error(self.path, option, e) from None

    def write(self, data) -> None:
        try:
            self.f.write(data)
        except OSError as e:
            self.abort()
            raise _write_error(self.path, self.option, e) from None

    def finish(self) -> None:
        """Complete the content (flush and close: a full device fails here); not yet in place."""
        if self.f is None or self.f.closed:
            return
        try:
            self.f.close()
        except OSError as e:
            self.abort()
            raise _write_error(self.path, self.option, e) from None

    def publish(self) -> None:
        """Rename the completed temporary file over the target (nothing to do for a device)."""
        if self.tmp is None:
            return
        try:
            os.chmod(self.tmp, 0o666 & ~_umask())
            os.replace(self.tmp, self.target)
        except OSError as e:
            self.abort()
            raise _write_error(self.path, self.option, e) from None
        self.tmp = None

    def commit(self) -> None:
        self.finish()
        self.publish()

    def abort(self) -> None:
        """Drop the temporary file (never raises)."""
        if self.f is not None:
            with contextlib.suppress(OSError):
                self.f.close()
        if self.tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.tmp)
            self.tmp = None


def commit_all(files) -> None:
    """Commit several outputs together: all completed first, then all renamed into place, so a
    failure of one (a full disk, a full device) leaves none of them changed. Aborts all on error."""
    files = [f for f in files if f is not None]
    try:
        for f in files:
            f.finish()
        for f in files:
            f.publish()
    except BaseException:
        abort_all(files)
        raise


def abort_all(files) -> None:
    for f in files:
        if f is not None:
            f.abort()


def write_atomic(path, text: str, option: str | None = None) -> None:
    """Write ``text`` to ``path`` via a temporary file, so no half-written file is left."""
    out = stage_text(path, text, option)
    out.commit()


def stage_text(path, text: str, option: str | None = None) -> OutputFile:
    """``text`` written to the temporary file of ``path``, not yet committed."""
    out = OutputFile(path, option)
    try:
        out.write(text)
    except BaseException:
        out.abort()
        raise
    return out


def fmt_cell(v) -> str:
    """A table cell: booleans as 1/0, numbers to ten significant digits."""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    return f"{v:.10g}"


def save_figure(fig, path, commit: bool = True, option: str | None = None):
    """Write a matplotlib figure atomically, format from the extension of ``path``
    (``commit=False`` returns the uncommitted :class:`OutputFile`, for the caller to
    :meth:`~OutputFile.commit` or :meth:`~OutputFile.abort`)."""
    fmt = check_image_format(path, option)
    out = OutputFile(path, option, binary=True)
    try:
        fig.savefig(out.f, format=fmt, dpi=120)
        if commit:
            out.commit()
    except OSError as e:
        out.abort()
        raise _write_error(path, option, e) from None
    except BaseException:
        out.abort()
        raise
    return out


class CsvSink:
    """Streams column chunks (sweep points, Monte Carlo samples, time histories) into a CSV file
    written atomically (temp file, renamed at the end; a device is written directly), each chunk
    formatted whole (:class:`dualspin.csvformat.CsvFormatter`: the bytes of per-row ``"%.10g"``)."""

    def __init__(self, path, option: str | None = "--csv"):
        from .csvformat import CsvFormatter

        self.path = Path(path)
        self.out = OutputFile(path, option, binary=True)
        self.header = None
        self.formatter = CsvFormatter()

    def write(self, values: dict, cols: dict) -> None:
        data = {**values, **cols}
        if self.header is None:
            self.header = list(data)
            self.out.write((",".join(self.header) + "\n").encode())
        cols = [np.asarray(data[k]) for k in self.header]
        n = len(cols[0]) if cols else 0
        for i in range(0, n, CSV_BLOCK):       # the buffers stay bounded for a long column (simulate)
            for part in self.formatter.format([c[i:i + CSV_BLOCK] for c in cols]):
                self.out.write(part)

    def finish(self) -> None:
        self.out.finish()

    def publish(self) -> None:
        self.out.publish()

    def commit(self) -> None:
        self.out.commit()

    def abort(self) -> None:
        self.out.abort()


CSV_BLOCK = 1 << 16            # rows formatted at once by CsvSink


# -- Apache Parquet: the columnar format of large sweeps and Monte Carlo runs ---------------------

PARQUET_ROW_GROUP = 1 << 16    # rows per row group, at least (smaller chunks are gathered)
STORED_UNITS = ("SI (kg m^2, N m/rad, rad/s, s, N/m, N s/m, kg, m), Hz for frequency keys and *_hz columns, "
                "angles in degrees, damping ratios as fractions; each column's unit is in its field metadata")


def check_parquet_target(path, option: str | None = "--out") -> Path:
    """:func:`check_target` for a Parquet file: the name must end in ``.parquet``."""
    if Path(os.fspath(path)).suffix.lower() != ".parquet":
        raise DualSpinError(f"{path}: a Parquet file name must end in .parquet", option)
    return check_target(path, option)


def dataset_metadata(command: str, design, source: str, keys, version: str, **extra) -> dict[str, str]:
    """The key-value metadata of a Parquet file (docs/reference.md, "Parquet"): the dualspin version,
    the command, the configuration (as given, its name, and the table as loaded, in JSON), the
    units of the stored values, the varied keys, and ``extra`` (JSON unless text) as ``dualspin.KEY``."""
    meta = {"dualspin.version": version, "dualspin.command": command, "dualspin.config": str(source),
            "dualspin.name": design.name, "dualspin.configuration": json.dumps(_clean(design.raw), default=str),
            "dualspin.units": STORED_UNITS, "dualspin.keys": json.dumps(list(keys))}
    for k, v in extra.items():
        meta[f"dualspin.{k}"] = v if isinstance(v, str) else json.dumps(_clean(v), allow_nan=False)
    return meta


def _arrow_array(pa, a: np.ndarray, type_):
    """An Arrow array of ``type_`` (``pa.from_numpy_dtype`` of a column) over the numpy column ``a``:
    its buffer itself (booleans bit-packed), without ``pa.array``'s pandas checks (whose first call
    imports pandas where it is installed: 0.2 s)."""
    if type_ == pa.bool_():
        buf = pa.py_buffer(np.packbits(a.astype(bool, copy=False), bitorder="little"))
    else:
        buf = pa.py_buffer(np.ascontiguousarray(a, dtype=type_.to_pandas_dtype()))
    return pa.Array.from_buffers(type_, len(a), [None, buf])


class ParquetSink:
    """Streams column chunks (sweep points, Monte Carlo samples) into an Apache Parquet file
    (pyarrow's ``ParquetWriter``, one row group per :data:`PARQUET_ROW_GROUP` rows or more), written
    atomically like every output (temp file renamed at commit; a device or FIFO written directly).

    The column types are those of the arrays (float64, bool, int8/int64); ``fields(key)`` gives each
    column's field metadata (label, symbol, unit, ...) and ``metadata`` the file's key-value metadata.
    Values are stored as computed (SI), non-finite ones as IEEE NaN and +-inf, none null."""

    def __init__(self, path, option: str | None = "--out", fields=None, metadata: dict | None = None,
                 row_group: int = PARQUET_ROW_GROUP):
        self.path = Path(path)
        self.option = option
        self.fields = fields or (lambda key: {})
        self.metadata = dict(metadata or {})
        self.row_group = row_group
        self.schema = None
        self.writer = None
        self._pending: list = []
        self._rows = 0
        self.out = OutputFile(path, option, binary=True)

    def _error(self, e: Exception) -> DualSpinError:
        self.abort()
        reason = getattr(e, "strerror", None) or str(e) or type(e).__name__
        return DualSpinError(f"{self.path}: cannot write: {reason}", self.option)

    def write(self, values: dict, cols: dict) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        data = {**values, **cols}
        try:
            if self.schema is None:
                self.schema = pa.schema(
                    [pa.field(k, pa.from_numpy_dtype(np.asarray(v).dtype), nullable=False,
                              metadata=self.fields(k) or None) for k, v in data.items()],
                    metadata=self.metadata)
                self.writer = pq.ParquetWriter(self.out.f, self.schema, compression="snappy",
                                               use_dictionary=False, write_statistics=True)
            table = pa.Table.from_arrays([_arrow_array(pa, np.asarray(data[f.name]), f.type) for f in self.schema],
                                         schema=self.schema)
            self._pending.append(table)
            self._rows += table.num_rows
            if self._rows >= self.row_group:
                self._flush()
        except (OSError, pa.ArrowException) as e:
            raise self._error(e) from None

    def _flush(self) -> None:
        import pyarrow as pa

        if self._pending:
            table = pa.concat_tables(self._pending)
            self._pending, self._rows = [], 0
            self.writer.write_table(table, row_group_size=max(table.num_rows, 1))

    def finish(self) -> None:
        """Write the last row group and the footer, and complete the file (not yet in place)."""
        import pyarrow as pa

        try:
            if self.writer is not None:
                self._flush()
                self.writer.close()
                self.writer = None
        except (OSError, pa.ArrowException) as e:
            raise self._error(e) from None
        self.out.finish()

    def publish(self) -> None:
        self.out.publish()

    def commit(self) -> None:
        self.finish()
        self.publish()

    def abort(self) -> None:
        """Drop the temporary file (never raises)."""
        if self.writer is not None:
            with contextlib.suppress(Exception):
                self.writer.close()
            self.writer = None
        self._pending = []
        self.out.abort()


# -- a folder of outputs, swapped in whole --------------------------------------------------------

def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux ``renameat2(RENAME_EXCHANGE)``); False where unsupported."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


class StagedDir:
    """The files of one output folder, written into a staging folder beside it and swapped in at
    :meth:`commit`, so the folder holds either its old set of files or the new set, never a mix.

    ``names`` are the files the program writes there; an existing folder holding anything else is
    refused (it would be replaced), before any computation."""

    def __init__(self, path, names, option: str | None = None):
        self.path = Path(path)
        self.option = option
        self.target = _resolve(path)
        self.stage: Path | None = None
        if self.target.exists() and not self.target.is_dir():
            raise DualSpinError(f"{path}: exists and is not a directory", option)
        if self.target.is_dir():
            other = sorted(set(os.listdir(self.target)) - set(names))
            if other:
                raise DualSpinError(f"{path}: holds files dualspin does not write there ({', '.join(other[:3])}"
                                    f"{', ...' if len(other) > 3 else ''}); use a new or empty directory",
                                    option)
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            self.stage = Path(tempfile.mkdtemp(dir=self.target.parent, prefix=f".{self.target.name}.",
                                               suffix=".tmp"))
        except OSError as e:
            raise _write_error(path, option, e, "cannot create") from None

    def file(self, name: str) -> Path:
        return self.stage / name

    def commit(self) -> None:
        try:
            if self.target.is_dir():
                shutil.copymode(self.target, self.stage)
                if not _exchange(self.stage, self.target):
                    old = Path(tempfile.mkdtemp(dir=self.target.parent, prefix=f".{self.target.name}.",
                                                suffix=".old"))
                    os.replace(self.target, old / "d")
                    os.replace(self.stage, self.target)
                    self.stage = old
                shutil.rmtree(self.stage, ignore_errors=True)   # now the old set
            else:
                os.chmod(self.stage, 0o777 & ~_umask())
                os.replace(self.stage, self.target)
            self.stage = None
        except OSError as e:
            self.abort()
            raise _write_error(self.path, self.option, e) from None

    def abort(self) -> None:
        if self.stage is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
            self.stage = None
