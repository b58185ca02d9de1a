"""Issue 13, item 2, columnar output: ``sweep`` and ``montecarlo`` write Apache Parquet (``--out
F.parquet``) and CSV (``--csv``) through writers of whole columns.

* CSV: the vectorised writer's bytes equal the old per-row ``"%.10g"`` formatting (kept as
  ``csvformat.csv_rows_per_row``) on random data with NaN, infinities, negative zero, subnormals,
  huge values and exact rounding ties, and through the command line.
* Parquet: readable by pyarrow and pandas (polars and DuckDB when installed) with the values of
  ``--json`` (SI, bit for bit), a field metadata of label, symbol and unit per column from
  ``dualspin.display``, and the file's key-value metadata (units, configuration, version, keys).
* ``--out`` has every output's guarantees: checked before any computation, atomic, committed with
  ``--csv``/``--plot`` or not at all, removed on Ctrl-C, SIGTERM or an error.
* Monte Carlo streams its per-sample rows (drawn parameters and results) as they are computed.
"""

from __future__ import annotations

import json
import math
import os
import signal
import stat
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import dualspin
import dualspin.montecarlo
import dualspin.output
import dualspin.sweep
from dualspin import montecarlo as mc
from dualspin import sweep as sw
from dualspin.csvformat import MIN_SPLIT_ROWS, CsvFormatter, csv_rows, csv_rows_per_row
from dualspin.display import column_metadata, entry, stored_unit

from .conftest import run_with_peak, without_progress
from .test_hardening_outputs import _device
from .test_sweep_cli import _assert_bad_input, _main, _strict_loads

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

SWEEP = ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:11",
         "--vary", "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:4", "--exact"]
MC = ["montecarlo", "paper_despin", "--samples", "3000", "--seed", "7", "--chunk", "256",
      "--disperse", "vehicle.Ixz_payload=normal(30,12) slug*ft**2",
      "--disperse", "controller.gain=uniform(0.05,1.2) ft*lbf/deg"]


# -- CSV: the vectorised writer prints what the per-row writer printed --------------------------------

EDGES = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 1e-5, -1e-5, 1e-4, 9.99999999995e-5, 1e10,
                  9999999999.5, 9999999999.4, 12345678905.0, 12345678915.0, 0.5, 2.5, 1e16, 1e22, 1e23, 1e100,
                  5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308,
                  0.1, 1 / 3, 123456.789, 1.0000000005, 1.0000000015, 100.0, 1e-300, 4.35e-5])


def _columns(seed: int, n: int) -> list:
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2**64, n, dtype=np.uint64).view(np.float64)      # every exponent, NaN payloads
    with np.errstate(over="ignore", under="ignore"):
        wide = rng.normal(size=n) * 10.0 ** rng.uniform(-330, 310, n)     # huge, tiny, infinite, zero
    q, e = rng.integers(10**9, 10**10, n), rng.integers(-320, 300, n)
    with np.errstate(over="ignore", under="ignore"):
        ties = (q + 0.5) * 10.0 ** (e - 9.0)                              # near and exact rounding ties
    exact_ties = (rng.integers(10**9, 10**10, n) * 10 + 5).astype(float)   # 11 digits ending in 5: exact ties
    smooth = np.linspace(-3, 7, n) ** 3                                    # a sweep's smooth column
    edges = rng.choice(EDGES, n)
    i64 = rng.integers(-2**63, 2**63 - 1, n, dtype=np.int64, endpoint=True)
    i64[:3] = [-2**63, 2**63 - 1, 0]
    return [bits, wide, ties, exact_ties, smooth, edges, rng.random(n) < 0.5, i64,
            rng.integers(0, 3, n).astype(np.int8), rng.integers(0, 1000, n, dtype=np.uint64),
            rng.normal(size=n).astype(np.float32), -edges]


@pytest.mark.parametrize("seed", range(6))
def test_csv_bytes_equal_the_per_row_formatting(seed):
    cols = _columns(seed, 30_000)
    want = csv_rows_per_row(cols).encode()
    assert csv_rows(cols) == want
    two = CsvFormatter(threads=2)                          # in two halves on two threads, buffers reused
    for _ in range(2):
        assert b"".join(bytes(p) for p in two.format(cols)) == want
    assert len(cols[0]) >= MIN_SPLIT_ROWS and len(two.format(cols)) == 2


def test_csv_edge_values_one_by_one():
    """Each edge value alone, as a float column and with an int column beside it."""
    for x in EDGES:
        for cols in ([np.array([x])], [np.array([x, -x]), np.array([True, False])]):
            assert csv_rows(cols) == csv_rows_per_row(cols).encode(), x


def test_csv_ties_are_decided_by_python():
    """An exact tie (12345678905 to 10 digits) goes back to Python's correctly rounded ``%``: half to even."""
    from dualspin import csvformat

    col = np.array([12345678905.0, 12345678915.0, 1.5])
    assert csv_rows([col]) == b"1.23456789e+10\n1.234567892e+10\n1.5\n"
    kernel = csvformat._kernel()
    pow10, dig4 = csvformat._TABLES
    out = np.empty(100, np.uint8)
    p, cell = kernel(col[None, :], np.empty((0, 3), np.int64), np.zeros(1, np.int8), np.zeros(1, np.int64),
                     3, pow10, dig4, out, 0, 0)
    assert (p, cell) == (0, 0)                             # handed back at once


def test_csv_other_dtypes_fall_back_to_the_per_row_writer():
    cols = [np.array([1.5, 2.5]), np.array([0.1, 7], dtype=object)]
    assert csv_rows(cols) == csv_rows_per_row(cols).encode()
    big = np.array([2**64 - 1, 0], dtype=np.uint64)
    assert csv_rows([big]) == b"18446744073709551615\n0\n"


def test_sweep_csv_is_byte_for_byte_the_old_format(tmp_path):
    f = tmp_path / "s.csv"
    rc, out, err = _main(*SWEEP, "--csv", f, "--chunk", "7")
    assert rc == 0, err
    d = dualspin.load_example("paper_despin")
    axes = [sw.parse_vary(d, SWEEP[3]), sw.parse_vary(d, SWEEP[5])]
    text, header = "", None
    for _, values, cols in sw.run(d, axes, True, chunk=7):
        data = {**values, **cols}
        header = header or ",".join(data) + "\n"
        text += csv_rows_per_row(list(data.values()))
    assert f.read_bytes() == (header + text).encode()


# -- Parquet: what a reader sees ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def sweep_json():
    rc, out, err = _main(*SWEEP, "--json")
    assert rc == 0, err
    return _strict_loads(out)


@pytest.fixture(scope="module")
def sweep_parquet(tmp_path_factory, sweep_json):
    f = tmp_path_factory.mktemp("pq") / "s.parquet"
    rc, out, err = _main(*SWEEP, "--out", f, "--units", "imperial")
    assert rc == 0, err
    assert f"wrote {f}" in out
    assert sorted(os.listdir(f.parent)) == ["s.parquet"]           # no temporary file left
    return f


def _json_column(points, key):
    v = [p[key] for p in points]
    return np.array([math.nan if x is None else x for x in v], dtype=float if not isinstance(v[0], bool) else bool)


def test_parquet_holds_the_json_values(sweep_parquet, sweep_json):
    table = pq.read_table(sweep_parquet)
    points = sweep_json["points"]
    assert table.column_names == list(points[0])                   # the JSON's (and the CSV's) order
    assert table.num_rows == len(points) == 44
    for name in table.column_names:
        got = table.column(name).to_numpy()
        want = _json_column(points, name)
        if want.dtype == bool:
            assert got.dtype == bool and np.array_equal(got, want), name
        else:   # JSON null is a non-finite value; the rest is the same double
            fin = np.isfinite(got)
            assert np.array_equal(np.isnan(want), ~fin), name
            assert np.array_equal(got[fin], want[fin]), name
    assert table.schema.field("nutation.root_method").type == pa.int8()
    assert table.schema.field("nutation.stable").type == pa.bool_()


def test_parquet_field_metadata_comes_from_the_display_registry(sweep_parquet):
    schema = pq.read_schema(sweep_parquet)
    for field in schema:
        meta = {k.decode(): v.decode() for k, v in field.metadata.items()}
        e = entry(field.name)
        assert meta["label"] == e.label and meta["symbol"] == e.symbol, field.name
        assert meta["unit"] == stored_unit(field.name), field.name
        assert set(meta) == {"label", "symbol", "unit", "display_unit", "display_factor"}
    meta = lambda k: {a.decode(): b.decode() for a, b in schema.field(k).metadata.items()}  # noqa: E731
    assert meta("vehicle.Ixz_payload") | {"display_factor": None} == {
        "label": "payload product of inertia", "symbol": "Ixz^P", "unit": "kg*m**2", "display_unit": "slug*ft**2",
        "display_factor": None}
    assert float(meta("vehicle.Ixz_payload")["display_factor"]) == pytest.approx(1 / 1.3558179483314004, rel=1e-12)
    assert meta("vehicle.spin_rate")["unit"] == "rad/s" and meta("vehicle.spin_rate")["display_unit"] == "rpm"
    z = meta("nutation.damping_ratio_exact")
    assert (z["unit"], z["display_unit"], z["display_factor"]) == ("", "%", "100.0")       # stored as a fraction
    assert meta("nutation.tau_exact_s")["unit"] == "s" and meta("nutation.phase_deg")["unit"] == "deg"


def test_parquet_file_metadata(sweep_parquet):
    meta = {k.decode(): v.decode() for k, v in pq.read_schema(sweep_parquet).metadata.items()}
    assert meta["dualspin.version"] == dualspin.__version__
    assert meta["dualspin.command"] == "sweep" and meta["dualspin.config"] == "paper_despin"
    assert "SI" in meta["dualspin.units"] and "damping ratios as fractions" in meta["dualspin.units"]
    assert json.loads(meta["dualspin.keys"]) == ["vehicle.spin_rate", "vehicle.Ixz_payload"]
    assert json.loads(meta["dualspin.configuration"]) == dualspin.load_example("paper_despin").raw
    grid = json.loads(meta["dualspin.grid"])
    assert [(g["key"], g["n"], g["spacing"]) for g in grid] == [("vehicle.spin_rate", 11, "linear"),
                                                                 ("vehicle.Ixz_payload", 4, "linear")]
    assert grid[0]["start"] == pytest.approx(20 * 2 * math.pi / 60, rel=1e-15)
    assert json.loads(meta["dualspin.exact"]) is True
    assert meta["dualspin.grid_order"] == "first key varies fastest"


def test_pandas_reads_it(sweep_parquet, sweep_json):
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(sweep_parquet)
    assert list(df.columns) == list(sweep_json["points"][0]) and len(df) == 44
    assert df["nutation.stable"].dtype == bool
    np.testing.assert_array_equal(df["nutation.tau_exact_s"].to_numpy(),
                                  _json_column(sweep_json["points"], "nutation.tau_exact_s"))


def test_polars_reads_it(sweep_parquet, sweep_json):
    pl = pytest.importorskip("polars")
    df = pl.read_parquet(sweep_parquet)
    assert df.columns == list(sweep_json["points"][0]) and df.height == 44


def test_duckdb_reads_it(sweep_parquet, sweep_json):
    duckdb = pytest.importorskip("duckdb")
    (n, tau), = duckdb.sql(f"select count(*), max(\"nutation.tau_exact_s\") from '{sweep_parquet}'").fetchall()
    assert n == 44
    assert tau == max(p["nutation.tau_exact_s"] for p in sweep_json["points"])


def test_parquet_is_streamed_in_row_groups(tmp_path):
    """200,000 points in chunks of 65,536: four row groups, the grid in order."""
    f = tmp_path / "big.parquet"
    rc, out, err = _main("sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:400",
                         "--vary", "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:500", "--out", f)
    assert rc == 0, err
    meta = pq.ParquetFile(f).metadata
    assert meta.num_rows == 200_000 and meta.num_row_groups == 4
    spin = pq.read_table(f, columns=["vehicle.spin_rate"]).column(0).to_numpy()
    d = dualspin.load_example("paper_despin")
    np.testing.assert_array_equal(spin[:400], sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:400").values)
    assert np.array_equal(spin[400:800], spin[:400])


def test_small_chunks_are_gathered_into_one_row_group(tmp_path):
    f = tmp_path / "s.parquet"
    rc, out, err = _main(*SWEEP, "--out", f, "--chunk", "5")
    assert rc == 0, err
    assert pq.ParquetFile(f).metadata.num_row_groups == 1


# -- Monte Carlo: every sample, streamed ----------------------------------------------------------------

def test_montecarlo_streams_every_sample(tmp_path):
    pf, cf = tmp_path / "m.parquet", tmp_path / "m.csv"
    rc, out, err = _main(*MC, "--json")
    assert rc == 0, err
    summary = _strict_loads(out)
    rc, out2, err = _main(*MC, "--json", "--out", pf, "--csv", cf)
    assert rc == 0, err
    assert _strict_loads(out2) == summary                           # the summary is unchanged
    d = dualspin.load_example("paper_despin")
    disps = [mc.parse_disperse(d, MC[9]), mc.parse_disperse(d, MC[11])]
    parts = [mc._chunk(d, disps, 7, i, min(256, 3000 - 256 * i), True) for i in range(12)]
    data = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
    data.update({k: np.concatenate([p[1][k] for p in parts]) for k in parts[0][1]})
    table = pq.read_table(pf)
    assert table.column_names == list(data) and table.num_rows == 3000
    for k, v in data.items():
        np.testing.assert_array_equal(table.column(k).to_numpy(), v, err_msg=k)
    assert cf.read_bytes() == (",".join(data) + "\n").encode() + csv_rows_per_row(list(data.values())).encode()
    stable = table.column("nutation.stable").to_numpy()
    assert summary["p_unstable"]["nutation"] == pytest.approx(1 - stable.mean(), abs=0)
    for w in summary["worst"]["nutation"]:                          # a worst case's index is its row
        row = w["index"]
        assert w["vehicle.Ixz_payload"] == data["vehicle.Ixz_payload"][row]
        assert w["damping_ratio_net_exact"] == data["nutation.damping_ratio_net_exact"][row]
    meta = {k.decode(): v.decode() for k, v in pq.read_schema(pf).metadata.items()}
    assert meta["dualspin.command"] == "montecarlo"
    assert json.loads(meta["dualspin.keys"]) == ["vehicle.Ixz_payload", "controller.gain"]
    run = json.loads(meta["dualspin.montecarlo"])
    assert (run["samples"], run["seed"], run["chunk"], run["exact"]) == (3000, 7, 256, True)
    assert run["dispersions"] == [x.to_dict() for x in disps]
    assert sorted(os.listdir(tmp_path)) == ["m.csv", "m.parquet"]


def test_montecarlo_text_output_names_the_files(tmp_path):
    rc, out, err = _main(*MC, "--out", tmp_path / "m.parquet")
    assert rc == 0, err
    assert f"wrote {tmp_path / 'm.parquet'}" in out and "P(unstable)" in out


def test_montecarlo_sink_sees_every_sample_once():
    d = dualspin.load_example("paper_despin")
    disps = [mc.parse_disperse(d, MC[9])]
    seen = []
    r = mc.run(d, disps, 1000, 3, exact=False, chunk=300, workers=2,
               sink=lambda i0, values, cols: seen.append((i0, len(values["vehicle.Ixz_payload"]))))
    assert seen == [(0, 300), (300, 300), (600, 300), (900, 100)] and r.samples == 1000


# -- --out: every output's guarantees -----------------------------------------------------------------

@pytest.fixture
def no_compute(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the computation started before the output was validated")
    monkeypatch.setattr(dualspin.sweep, "run", boom)
    monkeypatch.setattr(dualspin.montecarlo, "run", boom)


BAD_OUT = [("csv-extension", "{tmp}/s.csv", ".parquet"), ("no-extension", "{tmp}/s", ".parquet"),
           ("tmp-extension", "{tmp}/s.parquet.tmp", ".parquet"), ("directory", "{tmp}/d.parquet", "directory"),
           ("proc", "/proc/x.parquet", "cannot"), ("under-a-file", "{tmp}/f/x.parquet", ""),
           ("empty", "", "")]


@pytest.mark.parametrize("command", ["sweep", "montecarlo"])
@pytest.mark.parametrize("case, path, needle", BAD_OUT, ids=[c[0] for c in BAD_OUT])
def test_bad_out_fails_before_the_computation(tmp_path, no_compute, command, case, path, needle):
    (tmp_path / "d.parquet").mkdir()
    (tmp_path / "f").write_text("a file\n")
    before = sorted(os.listdir(tmp_path))
    argv = SWEEP if command == "sweep" else MC
    rc, out, err = _main(*argv, "--out", path.replace("{tmp}", str(tmp_path)), "--csv", tmp_path / "s.csv")
    _assert_bad_input(rc, out, err, "--out", needle)
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize("command", ["sweep", "montecarlo"])
def test_out_and_csv_to_the_same_file_is_refused(tmp_path, no_compute, command):
    f = tmp_path / "x.parquet"
    rc, out, err = _main(*(SWEEP if command == "sweep" else MC), "--csv", f, "--out", f)
    _assert_bad_input(rc, out, err, "--out", "--csv")
    assert os.listdir(tmp_path) == []


def test_out_csv_and_plot_commit_together_or_not_at_all(tmp_path, monkeypatch):
    """The plot fails after the points are streamed: neither the Parquet file nor the CSV changes."""
    import dualspin.plots

    old = {n: f"old {n}\n" for n in ("s.parquet", "s.csv")}
    for n, t in old.items():
        (tmp_path / n).write_text(t)

    def fail(*a, **k):
        raise dualspin.DualSpinError("cannot draw", "--plot")
    monkeypatch.setattr(dualspin.plots, "save", fail)
    rc, out, err = _main(*SWEEP, "--out", tmp_path / "s.parquet", "--csv", tmp_path / "s.csv",
                         "--plot", tmp_path / "s.png")
    _assert_bad_input(rc, out, err, "--plot")
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == old


@pytest.mark.parametrize("command", ["sweep", "montecarlo"])
def test_interrupt_while_streaming_leaves_the_old_file(tmp_path, monkeypatch, command):
    (tmp_path / "s.parquet").write_text("old\n")
    calls = []
    real = dualspin.output.ParquetSink.write

    def write(self, values, cols):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(self, values, cols)
    monkeypatch.setattr(dualspin.output.ParquetSink, "write", write)
    argv = SWEEP + ["--chunk", "10"] if command == "sweep" else MC
    rc, out, err = _main(*argv, "--out", tmp_path / "s.parquet", "--csv", tmp_path / "s.csv")
    assert rc == 130 and err == "dualspin: interrupted\n"
    assert sorted(os.listdir(tmp_path)) == ["s.parquet"] and (tmp_path / "s.parquet").read_text() == "old\n"


def test_sigterm_while_writing_parquet_removes_the_temporary_file(tmp_path):
    out = tmp_path / "big.parquet"
    p = subprocess.Popen([sys.executable, "-m", "dualspin.cli", "sweep", "paper_despin", "--vary",
                          "vehicle.spin_rate=20rpm:120rpm:30000000", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not [f for f in os.listdir(tmp_path) if f.endswith(".tmp") and os.path.getsize(tmp_path / f)]:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() - t0 < 60, "no temporary file appeared"
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert (p.returncode, without_progress(stderr), stdout) == (143, "dualspin: interrupted\n", "")
    assert os.listdir(tmp_path) == []


def test_parquet_to_a_fifo_is_written_in_place(tmp_path):
    fifo = tmp_path / "pipe.parquet"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    rc, out, err = _main(*SWEEP, "--out", fifo)
    reader.join(10)
    assert rc == 0, err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and os.listdir(tmp_path) == ["pipe.parquet"]
    assert pq.read_table(pa.BufferReader(got[0])).num_rows == 44


def test_parquet_to_a_full_device_is_a_clean_error(tmp_path):
    full = _device(tmp_path, "full.parquet", 7)
    rc, out, err = _main("sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:100000", "--out", full)
    _assert_bad_input(rc, "", err, "--out", "No space left")
    assert stat.S_ISCHR(os.lstat(full).st_mode) and os.listdir(tmp_path) == ["full.parquet"]


def test_parquet_symlink_target_is_followed(tmp_path):
    (tmp_path / "real").mkdir()
    link = tmp_path / "link.parquet"
    link.symlink_to(tmp_path / "real" / "data.parquet")
    rc, out, err = _main(*SWEEP, "--out", link)
    assert rc == 0, err
    assert os.path.islink(link) and pq.read_table(link).num_rows == 44
    assert os.listdir(tmp_path / "real") == ["data.parquet"]


def test_every_column_has_metadata():
    """The registry names every column a sweep or a Monte Carlo run writes (no field without a unit)."""
    for example, vary in [("paper_despin", "vehicle.spin_rate=20rpm:120rpm:3"),
                          ("paper_pointing", "flex_modes.0.frequency=5Hz:60Hz:3"),
                          ("paper_pointing_no_notch", "controller.gain=0.1:1:3")]:
        d = dualspin.load_example(example)
        for _, values, cols in sw.run(d, [sw.parse_vary(d, vary)], True):
            assert all(column_metadata(k) for k in {**values, **cols}), example


# -- scale ------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_1e7_point_closed_form_sweep_to_parquet_streams_within_1_GB(tmp_path):
    """10^7 points streamed row group by row group: the command's peak RSS stays under 1 GB. Their 23
    float64 columns alone are 1.8 GB (the file, snappy-compressed, 1.3 GB), so a writer that kept the
    points, or their encoded pages, until the end could not pass; the peak does not grow with the
    number of points beyond that (a row group at a time), which is why 10^7 tells as much as 10^8. The
    10^8-point run (12 GB; about 40 s on 2 cores) and its peak are figures of
    ``benchmarks/bench_output.py`` (``make bench``), not of the suite. The file goes to /dev/null
    through a symlink named .parquet, written in place like any device, so the test exercises the
    whole writer (encoding, compression, the file's writes) but not the disk. The command runs under
    a small parent of its own, whose RUSAGE_CHILDREN is the command's alone.

    ``--out`` adds the writer to the pipeline of a summary-only sweep (the same chunks, summary and
    boundary finder; the same stdout), so the streamed summary is checked here too, and the
    summary-only command in ``test_batch.test_closed_form_summary_sweep_streams_in_bounded_memory``."""
    link = tmp_path / "s.parquet"
    link.symlink_to(os.devnull)
    rc, stdout, stderr, peak_kb = run_with_peak("sweep", "paper_despin",
                                                "--vary", "vehicle.spin_rate=20rpm:120rpm:10000",
                                                "--vary", "vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:1000",
                                                "--out", link, timeout=600)
    assert rc == 0, stderr
    assert "10000000 points" in stdout
    assert peak_kb < 1024 * 1024, f"peak RSS {peak_kb / 1024:.0f} MB"
    assert math.isfinite(float(stdout.split("nutation.tau_closed_form_s: ")[1].split(" ..")[0]))
