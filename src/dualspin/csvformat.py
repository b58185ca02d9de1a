"""CSV text of whole chunks of columns: the bytes of per-row ``"%.10g"`` formatting, without a Python
object per number.

The format (that of dualspin's first CSV writer, :func:`csv_rows_per_row`, kept as the reference): a
header of the keys (written by :class:`dualspin.output.CsvSink`), then one line per row, the cells
separated by commas, each line ending in ``\\n``; a float as ``"%.10g" % x`` (``nan``, ``inf``,
``-inf``, ``-0``, ``1.234567891e+20``), a boolean as 0 or 1, an integer as ``"%d"``.

:class:`CsvFormatter` writes the same bytes from whole columns: a compiled loop (numba, cached on
disk) renders every row of a chunk into one byte buffer, in two halves on two threads where there are
two cores. A finite float x != 0 is rounded to 10 significant digits from y = |x| 10^(9 - E) (E its
decimal exponent, so 10^9 <= y < 10^10), computed with two correctly rounded powers of ten (a table
built by Python's ``float("1e-150")``, ...) and two products: within 4.5e-16 y of the exact value.
Rounding y to an integer is then exact unless its fraction lies within that error of one half; the
loop hands every y within 1e-15 y of a half (an exact tie, or a near one: about 1 value in 10^5)
back to Python's correctly rounded ``%``, so every digit is the one ``"%.10g" % x`` prints, and the
layout (fixed for -4 <= E < 10, else d.ddde+XX with at least two exponent digits; trailing zeros
dropped) is printf's. ``tests/test_parquet_output.py`` compares the two writers byte for byte.
"""

from __future__ import annotations

import math
import os

import numpy as np

CELL_BYTES = 21          # the longest cell: "-" and 19 digits of an int64 (a float takes 17), and a comma
MIN_SPLIT_ROWS = 8192    # a chunk this long or longer is formatted in two halves at once
_POW10_OFFSET = 200      # pow10[k + 200] = 10^k, k in -200..200 (|9 - E| / 2 + 1 <= 168)

_KERNEL = None
_TABLES = None
_POOL = None


def csv_rows_per_row(arrays) -> str:
    """The rows of ``arrays`` (equal-length columns) formatted one row at a time: the reference
    implementation of the CSV text, and the writer of columns :class:`CsvFormatter` does not take."""
    arrs = [np.asarray(a) for a in arrays]
    fmt = ",".join("%d" if a.dtype == bool or a.dtype.kind in "iu" else "%.10g" for a in arrs)
    rows = zip(*[a.astype(int).tolist() if a.dtype == bool else a.tolist() for a in arrs])
    return "\n".join(fmt % r for r in rows) + "\n"


def _render(F, I, code, index, n, pow10, dig4, out, p, cell):  # pragma: no cover - compiled by numba
    """Render the cells from flat index ``cell`` (row-major) up to row ``n`` into ``out`` from byte
    ``p``; column j is ``F[index[j]]`` (``code[j]`` 0, float64) or ``I[index[j]]`` (1, int64). Returns
    ``(p, cell)``: ``cell == n * m`` when every row is written, else the cell the caller formats (a
    rounding tie, or the int64 minimum) before resuming at ``cell + 1``."""
    m = code.shape[0]
    dig = np.empty(24, np.uint8)
    i0 = cell // m
    j0 = cell - i0 * m
    for i in range(i0, n):
        for j in range(j0, m):
            if code[j] == 0:
                x = F[index[j], i]
                if x != x:
                    out[p] = 110                                    # nan
                    out[p + 1] = 97
                    out[p + 2] = 110
                    p += 3
                elif x == np.inf or x == -np.inf:
                    if x < 0:
                        out[p] = 45
                        p += 1
                    out[p] = 105                                    # inf
                    out[p + 1] = 110
                    out[p + 2] = 102
                    p += 3
                elif x == 0.0:
                    if math.copysign(1.0, x) < 0:
                        out[p] = 45
                        p += 1
                    out[p] = 48
                    p += 1
                else:
                    ax = abs(x)
                    mant, k2 = math.frexp(ax)                       # ax = mant 2^k2, 0.5 <= mant < 1:
                    e = int(math.floor((k2 + 2.0 * mant - 2.0) * 0.30102999566398120))  # E, or E +- 1
                    y = 0.0
                    for _ in range(4):
                        s = 9 - e
                        s1 = s // 2
                        y = ax * pow10[s1 + 200] * pow10[s - s1 + 200]
                        if y >= 1e10:
                            e += 1
                        elif y < 1e9:
                            e -= 1
                        else:
                            break
                    fl = math.floor(y)
                    fr = y - fl
                    if not (1e9 <= y < 1e10) or abs(fr - 0.5) <= 1e-15 * y:
                        return p, i * m + j                         # a tie: the caller decides
                    q = int(fl)
                    if fr > 0.5:
                        q += 1
                    if q >= 10000000000:
                        q = 1000000000
                        e += 1
                    if x < 0:
                        out[p] = 45
                        p += 1
                    sci = e < -4 or e >= 10
                    o = 1 - e if (e < 0 and not sci) else 1         # where the 10 digits go
                    if o > 1:
                        out[p] = 48                                 # 0.000ddd
                        out[p + 1] = 46
                        out[p + 2] = 48
                        out[p + 3] = 48
                        out[p + 4] = 48
                    a = q // 100000000
                    r = q - a * 100000000
                    b = r // 10000
                    c = r - b * 10000
                    w = p + o
                    out[w] = dig4[4 * a + 2]
                    out[w + 1] = dig4[4 * a + 3]
                    for t in range(4):
                        out[w + 2 + t] = dig4[4 * b + t]
                        out[w + 6 + t] = dig4[4 * c + t]
                    nd = 10
                    while out[w + nd - 1] == 48:
                        nd -= 1
                    if sci:                                         # d.ddde+XX
                        out[p] = out[p + 1]
                        if nd > 1:
                            out[p + 1] = 46
                            p += nd + 1
                        else:
                            p += 1
                        out[p] = 101
                        if e < 0:
                            out[p + 1] = 45
                            e = -e
                        else:
                            out[p + 1] = 43
                        if e >= 100:
                            out[p + 2] = 48 + e // 100
                            out[p + 3] = 48 + (e // 10) % 10
                            out[p + 4] = 48 + e % 10
                            p += 5
                        else:
                            out[p + 2] = 48 + e // 10
                            out[p + 3] = 48 + e % 10
                            p += 4
                    elif o == 1:                                    # ddd.ddd
                        for t in range(e + 1):
                            out[p + t] = out[p + 1 + t]
                        if nd > e + 1:
                            out[p + e + 1] = 46
                            p += nd + 1
                        else:
                            p += e + 1
                    else:
                        p += o + nd
            else:
                v = I[index[j], i]
                if v == -9223372036854775807 - 1:
                    return p, i * m + j
                if v < 0:
                    out[p] = 45
                    p += 1
                    v = -v
                nd = 0
                while True:
                    dig[nd] = 48 + v % 10
                    nd += 1
                    v //= 10
                    if v == 0:
                        break
                for t in range(nd - 1, -1, -1):
                    out[p] = dig[t]
                    p += 1
            out[p] = 44 if j < m - 1 else 10
            p += 1
        j0 = 0
    return p, n * m


def _kernel():
    """The compiled :func:`_render` and its tables (numba, cached on disk: compiled once)."""
    global _KERNEL, _TABLES
    if _KERNEL is None:
        from numba import njit

        pow10 = np.array([float(f"1e{k}") for k in range(-_POW10_OFFSET, _POW10_OFFSET + 1)])
        dig4 = np.frombuffer(b"".join(b"%04d" % k for k in range(10000)), np.uint8).copy()
        _TABLES = (pow10, dig4)
        _KERNEL = njit(cache=True, nogil=True)(_render)
    return _KERNEL


def _pool():
    global _POOL
    if _POOL is None:
        import concurrent.futures as cf

        _POOL = cf.ThreadPoolExecutor(1, thread_name_prefix="dualspin-csv")
    return _POOL


class CsvFormatter:
    """Formats chunks of equal-length columns into CSV lines (:func:`csv_rows_per_row`'s bytes),
    reusing its buffers from chunk to chunk; ``threads`` (default: 2 where there are 2 cores or more)
    format halves of a long chunk at once."""

    def __init__(self, threads: int | None = None):
        self.threads = threads if threads is not None else min(2, os.cpu_count() or 1)
        self._scratch: dict = {}

    def _buffer(self, name: str, size: int, dtype) -> np.ndarray:
        buf = self._scratch.get(name)
        if buf is None or buf.size < size:
            buf = self._scratch[name] = np.empty(max(size, 1), dtype)
        return buf[:size]

    def format(self, arrays) -> list:
        """The CSV lines of ``arrays``, as a list of byte buffers to write in order (valid until the
        next call)."""
        arrs = [np.asarray(a) for a in arrays]
        n = len(arrs[0]) if arrs else 0
        if n == 0:
            return []
        floats, ints, code, index = [], [], [], []
        for a in arrs:
            kind = a.dtype.kind
            if a.ndim != 1 or len(a) != n or kind not in "fbiu" or (kind == "u" and a.max() > np.iinfo(np.int64).max):
                return [csv_rows_per_row(arrs).encode()]
            group = floats if kind == "f" else ints
            code.append(0 if kind == "f" else 1)
            index.append(len(group))
            group.append(a)
        F = self._buffer("F", len(floats) * n, np.float64).reshape(len(floats), n)
        I = self._buffer("I", len(ints) * n, np.int64).reshape(len(ints), n)   # noqa: E741
        if floats:
            np.stack(floats, out=F)
        if ints:
            np.stack(ints, out=I)
        code, index = np.array(code, np.int8), np.array(index, np.int64)
        kernel = _kernel()
        parts = 2 if self.threads > 1 and n >= MIN_SPLIT_ROWS else 1
        bounds = [n * k // parts for k in range(parts + 1)]
        jobs = [(F, I, code, index, kernel, bounds[k], bounds[k + 1],
                 self._buffer(f"out{k}", (bounds[k + 1] - bounds[k]) * len(arrs) * CELL_BYTES, np.uint8))
                for k in range(parts)]
        if parts == 1:
            return [_rows(*jobs[0])]
        later = _pool().submit(_rows, *jobs[1])        # the second half on the other core
        try:
            first = _rows(*jobs[0])
        finally:
            second = later.result()
        return [first, second]


def _rows(F, I, code, index, kernel, r0: int, r1: int, buf: np.ndarray) -> memoryview:   # noqa: E741
    """Rows r0..r1 into ``buf``: the kernel, and Python's ``%`` for the cells it hands back."""
    pow10, dig4 = _TABLES
    m = code.size
    p, cell = 0, r0 * m
    while True:
        p, cell = kernel(F, I, code, index, r1, pow10, dig4, buf, p, cell)
        if cell >= r1 * m:
            return memoryview(buf)[:p]
        i, j = divmod(cell, m)
        k = index[j]
        text = ("%.10g" % float(F[k, i]) if code[j] == 0 else "%d" % int(I[k, i])).encode()
        text += b"," if j < m - 1 else b"\n"
        buf[p:p + len(text)] = np.frombuffer(text, np.uint8)
        p += len(text)
        cell += 1


def csv_rows(arrays) -> bytes:
    """The CSV lines of equal-length columns ``arrays``: :func:`csv_rows_per_row`'s bytes, from whole
    columns (:class:`CsvFormatter`)."""
    return b"".join(bytes(part) for part in CsvFormatter(threads=1).format(arrays))
