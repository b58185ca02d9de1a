"""Command line: a thin layer over the library (contract in ``docs/reference.md``).

Bad input exits with status 2 and one line on stderr naming the key; no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import math
import os
import sys
from pathlib import Path

# BLAS on one thread (before numpy loads OpenBLAS; a variable the user has set is kept): dualspin's
# matrices are small (a closed loop of a few dozen states, a 10 x 10 exponential), and a second
# BLAS thread hands every call over and back, which on a busy 2-core machine took 3 ms for a
# 10 x 10 solve against 12 us on one (an `analyze` of a digital loop: 16 % less CPU on one thread,
# idle; more when busy). The parallelism is the compiled kernels' threads and the worker
# processes, which inherit this.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .errors import DualSpinError

# numpy, pint and the numerical modules (``output``, ``textout`` and every study) are imported inside
# the commands, after ``main`` has installed its signal handling, so an interrupted start-up ends with
# one line, and ``--version``, ``--help`` and ``COMMAND --help`` import none of them (README, "Start-up").

EXIT_BAD_INPUT = 2


MAX_IN_MEMORY = 2_000_000
# the result columns a sweep prints (table or summary): loop-only and net, closed form and exact
SHOWN = ("tau_closed_form_s", "tau_exact_s", "damping_ratio_closed_form", "damping_ratio_exact",
         "tau_net_closed_form_s", "tau_net_exact_s", "damping_ratio_net_exact")


@contextlib.contextmanager
def _client(args):
    """The Dask client of ``--dask`` (None without it), closed on exit."""
    if not getattr(args, "dask", None):
        yield None
        return
    from .distributed import close, connect
    client = connect(args.dask)
    try:
        yield client
    finally:
        close(client)


def _int_in(name, lo: int, hi: int | None = None, what: str | None = None):
    """argparse type: an integer in [lo, hi) (hi None: no upper bound); ``what`` names the range."""
    def conv(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text[:40]!r}") from None
        if v < lo or (hi is not None and v >= hi):
            raise argparse.ArgumentTypeError(f"{name} must be {what or f'at least {lo}'}, got {text[:40]}")
        return v
    return conv


def _positive_int(name):
    return _int_in(name, 1)


def _seed(name):
    """A random seed: an integer from 0 to 2**64 - 1 (numpy refuses negative seeds)."""
    return _int_in(name, 0, 2**64, "an integer from 0 to 2**64 - 1")


def _finite_float(name):
    """argparse type: a finite float (no nan, no inf)."""
    def conv(text):
        import numpy as np

        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text[:40]!r}") from None
        if not np.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number, got {text[:40]!r}")
        return v
    return conv


def _path(name):
    """argparse type: a file or folder path, not empty and without NUL characters."""
    def conv(text):
        if not text.strip() or "\0" in text:
            raise argparse.ArgumentTypeError(f"{name} needs a file name, got {text[:40]!r}")
        return text
    return conv


def _check_plot_format(path) -> None:
    """``--plot F``: F must end in an image format matplotlib writes (.png, .svg, .pdf, ...)."""
    from .output import check_image_format

    check_image_format(path, "--plot")


def _check_outputs(args, *names) -> None:
    """Validate every output option given (``csv``, ``plot``, ``output``) before any computation:
    folder exists or can be created and is writable, not a folder, a known image format."""
    from .output import check_target

    flags = {"csv": "--csv", "plot": "--plot", "output": "-o"}
    seen = {}
    for name in names:
        path = getattr(args, name, None)
        if path is not None:
            real = check_target(path, flags[name], image=name == "plot")
            if real in seen and (real.is_file() or not real.exists()):   # a device may take both
                raise DualSpinError(f"{path} is also the file of {seen[real]}", flags[name])
            seen[real] = flags[name]


def _note_kernel_compile(points: int, modes: int = 1) -> None:
    """Say on stderr when this run compiles the batch kernels (the first sweep or Monte Carlo of
    COMPILED_MIN_POINTS points, or analysis of COMPILED_MIN_MODES modes, or more after installation;
    ``make demo`` compiles them beforehand)."""
    from .core import kernels
    if kernels.backend(points, modes=modes) == "compiled" and kernels.enabled() and not kernels.is_cached():
        print("dualspin: compiling the batch kernels (first run after installation only, about 30 s; "
              "`make demo` does it at set-up)", file=sys.stderr)


def cmd_sweep(args) -> int:
    import time

    import numpy as np

    from .output import CsvSink, abort_all, commit_all, dumps, fmt_cell
    from . import sweep as sw
    from .config import load
    from .progress import Progress
    from .display import pretty
    from .units import shorten

    d = load(args.config)
    axes = [sw.parse_vary(d, v) for v in args.vary]
    total = math.prod(a.n for a in axes)
    _note_kernel_compile(total)
    keep = args.json or args.plot or (total <= 60 and not args.csv and not args.out)
    if keep and total > MAX_IN_MEMORY:
        raise DualSpinError(f"{total} points are too many for --json/--plot/the terminal table "
                            f"(limit {MAX_IN_MEMORY}); stream them with --out F.parquet or --csv F", "--vary")
    if args.y and not args.plot:
        raise DualSpinError("--y only applies with --plot", "--y")
    if args.plot:  # fail fast, before the sweep runs and before any file is written
        _check_plot_format(args.plot)
    _check_outputs(args, "csv", "plot")
    if args.out:   # the Parquet file: .parquet, writable, not the file of --csv or --plot
        from .output import check_parquet_target
        real = check_parquet_target(args.out, "--out")
        for flag, other in (("--csv", args.csv), ("--plot", args.plot)):
            if other is not None and Path(os.path.realpath(other)) == real and (real.is_file() or not real.exists()):
                raise DualSpinError(f"{args.out} is also the file of {flag}", "--out")
    if args.plot:
        if args.y:
            names = [a.key for a in axes] + list(sw.evaluate(d, {}, args.exact, n=1))
            if args.y not in names:
                near = difflib.get_close_matches(args.y, names, n=3, cutoff=0.5)
                hint = (f"did you mean {', '.join(near)}?" if near else
                        f"columns are {', '.join(names[:6])}, ... ({len(names)} in all, in docs/reference.md)")
                raise DualSpinError(f"no result column {shorten(args.y)}; {hint}", "--y")
    bf, summ, parts = sw.BoundaryFinder(axes), sw.Summary(), []
    t0 = time.perf_counter()
    result, part, sinks = None, None, []
    try:
        if args.csv:
            sinks.append(CsvSink(args.csv))
        if args.out:
            from . import __version__
            from .display import column_metadata
            from .output import ParquetSink, dataset_metadata
            grid = [{"key": a.key, "start": float(a.at(0)), "stop": float(a.at(a.n - 1)), "n": a.n,
                     "spacing": "log" if a.log else "linear"} for a in axes]
            D = _display(args, d, axes)
            sinks.append(ParquetSink(args.out, "--out", fields=lambda k: column_metadata(k, D),
                                     metadata=dataset_metadata("sweep", d, args.config, [a.key for a in axes],
                                                               __version__, grid=grid, exact=args.exact,
                                                               grid_order="first key varies fastest")))
        with _client(args) as client, Progress(total, "sweep") as prog:
            for i0, values, cols in sw.run(d, axes, args.exact, chunk=args.chunk, workers=args.workers,
                                           client=client, progress=prog):
                bf.feed(i0, cols)
                summ.feed(cols)
                for sink in sinks:
                    sink.write(values, cols)
                if keep:
                    parts.append({**values, **cols})
        elapsed = time.perf_counter() - t0
        if keep:
            columns = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            result = sw.SweepResult(axes, columns, bf.found, args.exact)
        if args.plot:  # drawn before the CSV is committed: a failure leaves neither file
            from . import plots
            from .params import design_parameters
            fig = plots.sweep_figure(result, args.y, title=d.name, display=_display(args, d, axes),
                                     design_point=design_parameters(d))
            target = Path(args.plot)
            part = plots.save(fig, target, commit=False, option="--plot")
        commit_all([*sinks, part])   # all or none
    except BaseException:
        abort_all([*sinks, part])
        raise
    if args.json:
        print(dumps(result.to_dict()))
        return 0
    print(f"{d.name}: {total} points ({' x '.join(f'{a.key}[{a.n}]' for a in axes)}), "
          f"{'exact roots + closed form' if args.exact else 'closed form'}, {elapsed:.2f} s")
    D = _display(args, d, axes)
    if result is not None and total <= 60:
        show = [a.key for a in axes] + [k for k in result.columns if k.endswith(SHOWN + (".stable",))]
        head = [k + (f" [{pretty(D.unit(k))}]" if D.unit(k) else "") for k in show]
        width = [max(16, len(h)) for h in head]
        print("  ".join(f"{h:>{w}}" for h, w in zip(head, width)))
        for row in zip(*[result.columns[k].tolist() for k in show]):
            print("  ".join(f"{fmt_cell(v if isinstance(v, bool) else D.value(k, v)):>{w}}"
                            for k, v, w in zip(show, row, width)))
        print("  columns: " + "; ".join(f"{k}: {D.label(k)}" for k in show))
    else:
        s = summ.to_dict()
        for k, n in s["unstable_points"].items():
            print(f"  {k}: {n} of {s['points']} points unstable")
        for k, (lo, hi) in s["ranges"].items():
            if k.endswith(SHOWN):
                u = pretty(D.unit(k))
                print(f"  {k}: {D.value(k, lo):.6g} .. {D.value(k, hi):.6g}{' ' + u if u else ''}  "
                      f"({D.label(k, unit=False)})")
    for b in bf.found[:50]:
        at = ", ".join(f"{k} = {D.text(k, v, '{:.6g}')}" for k, v in b["at"].items())
        print(f"  boundary: {b['result']} changes sign ({b['direction']}) at {b['key']} = "
              f"{D.text(b['key'], b['crossing'], '{:.6g}')}{' where ' + at if at else ''}")
    if len(bf.found) > 50:
        print(f"  ... {len(bf.found) - 50} more boundaries (see --json)")
    for f in (args.csv, args.out, args.plot):
        if f:
            print(f"  wrote {f}")
    return 0


def _print_redraws_and_files(args, out) -> None:
    """The Monte Carlo text's last lines: the redrawn non-physical draws per key, the files written."""
    if out["rejected"]:
        print("  redrawn non-physical draws: " + ", ".join(f"{k} {v}" for k, v in out["rejected"].items()))
    for f in (args.csv, args.out):
        if f:
            print(f"  wrote {f}")


def _print_dispersions(D, dispersions) -> None:
    """One line per dispersed key, its numbers in the key's display unit (``D``)."""
    for disp in dispersions:
        key = disp["key"]
        print("  " + ", ".join(f"{k} {D.text(key, v, '{:.6g}')}" if isinstance(v, float) else f"{v}"
                               for k, v in disp.items()))


def cmd_montecarlo(args) -> int:
    from .output import CsvSink, abort_all, commit_all, dumps
    from . import montecarlo as mc
    from .config import load
    from .progress import Progress

    d = load(args.config)
    td = _td_options(args, d)        # --simulate: the time-domain Monte Carlo (dualspin.tdmc)
    if td is not None:
        from . import tdmc
        disps = [tdmc.parse_disperse(d, x) for x in args.disperse]
        reqs = [tdmc.parse_requirement(x) for x in args.require or ()]
    else:
        disps = [mc.parse_disperse(d, x) for x in args.disperse]
    if args.chunk is None:
        from .parallel import CHUNK
        args.chunk = tdmc.TD_CHUNK if td is not None else CHUNK
    _check_outputs(args, "csv")       # every output, before any computation
    _note_kernel_compile(args.samples)
    if td is not None and td.model == "nonlinear":
        from .core import nonlinear
        if not nonlinear.is_cached(batch=True):
            print("dualspin: compiling the batch nonlinear model (first run after installation only, a few seconds)",
                  file=sys.stderr)
    if args.out:
        from .output import check_parquet_target
        real = check_parquet_target(args.out, "--out")
        if args.csv is not None and Path(os.path.realpath(args.csv)) == real and (real.is_file() or not real.exists()):
            raise DualSpinError(f"{args.out} is also the file of --csv", "--out")
    sinks = []
    try:   # the per-sample rows (drawn parameters and results) streamed as they are computed
        if args.csv:
            sinks.append(CsvSink(args.csv))
        if args.out:
            from . import __version__
            from .display import column_metadata
            from .output import ParquetSink, dataset_metadata
            D = _display(args, d, disps)
            run_info = {"samples": args.samples, "seed": args.seed, "chunk": args.chunk,
                        "exact": not args.closed_form, "dispersions": [x.to_dict() for x in disps],
                        "row_order": "sample index (the index of worst)"}
            if td is not None:
                run_info["simulate"] = td.to_dict()
            sinks.append(ParquetSink(args.out, "--out", fields=lambda k: column_metadata(k, D),
                                     metadata=dataset_metadata("montecarlo", d, args.config, [x.key for x in disps],
                                                               __version__, montecarlo=run_info)))

        def stream(i0, values, cols):
            for sink in sinks:
                sink.write(values, cols)

        with _client(args) as client, Progress(args.samples, "montecarlo") as prog:
            if td is not None:
                r = tdmc.run(d, disps, args.samples, args.seed, td, reqs, chunk=args.chunk, workers=args.workers,
                             client=client, progress=prog, sink=stream if sinks else None)
            else:
                r = mc.run(d, disps, args.samples, args.seed, exact=not args.closed_form, chunk=args.chunk,
                           workers=args.workers, client=client, progress=prog, sink=stream if sinks else None)
        commit_all(sinks)   # all or none
    except BaseException:
        abort_all(sinks)
        raise
    if args.json:
        print(dumps(r.to_dict()))
        return 0
    out = r.to_dict()
    if td is not None:
        return _print_td_montecarlo(args, d, disps, out)
    print(f"{d.name}: {out['samples']} samples, seed {out['seed']}, "
          f"{'exact roots' if out['exact'] else 'closed form'}")
    D = _display(args, d, disps)
    _print_dispersions(D, out["dispersions"])
    for k, p in out["p_unstable"].items():
        print(f"  P(unstable) {k}: {p:.4%}")
    for k, q in out["percentiles"].items():
        print(f"  {k}: " + ", ".join(f"p{p} {D.text(k, v, '{:.5g}')}" for p, v in q.items()))
    for k, worst in out["worst"].items():
        print(f"  {len(worst)} least net-damped samples, {k}:")
        for w in worst:
            print("    " + ", ".join(f"{a} {D.text(a if '.' in a else f'{k}.{a}', b, '{:.6g}')}"
                                     for a, b in w.items() if a != "index") + f" (sample {w['index']})")
    _print_redraws_and_files(args, out)
    return 0


def _td_options(args, d):
    """``--simulate``'s :class:`dualspin.tdmc.TDOptions` (None without it); the options that need it
    refused without it."""
    if not args.simulate:
        for flag, given in (("--require", args.require), ("--duration", args.duration),
                            ("--settle-cone", args.settle_cone), ("--rtol", args.rtol), ("--atol", args.atol),
                            ("--samples-per-period", args.samples_per_period)):
            if given is not None:
                raise DualSpinError(f"{flag} needs --simulate linear|nonlinear (the time-domain Monte Carlo)", flag)
        return None
    if args.closed_form:
        raise DualSpinError("--closed-form does not apply to --simulate (each sample's exact root is "
                            "the linear prediction beside its simulation)", "--closed-form")
    from . import tdmc
    from .units import cli_quantity

    kw = {"model": args.simulate}
    if args.duration is not None:
        kw["duration"] = cli_quantity(args.duration, "--duration", "time")
    for name in ("rtol", "atol", "samples_per_period"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    if args.settle_cone is not None:
        kw["settle_cone_deg"] = math.degrees(cli_quantity(args.settle_cone if any(c.isalpha() for c in args.settle_cone)
                                                          else f"{args.settle_cone} deg", "--settle-cone", "angle"))
    opt = tdmc.TDOptions(**kw)
    opt.validate()
    return opt


def _print_td_montecarlo(args, d, disps, out) -> int:
    """The text summary of a time-domain Monte Carlo (``montecarlo --simulate``), every value with its unit."""
    D = _display(args, d, disps)
    sim = out["simulate"]
    how = (f"rtol {sim['rtol']:g}, " if sim["model"] == "nonlinear" else "exact matrix exponential, ")
    print(f"{d.name}: {out['samples']} samples, seed {out['seed']}, {sim['model']} simulation of "
          f"{sim['duration_s']:g} s each ({how}{sim['samples_per_period']} samples per period)")
    _print_dispersions(D, out["dispersions"])
    for k, p in out["p_unstable"].items():
        print(f"  P(unstable) {k} (linear analysis): {p:.4%}")
    med = out["median_tau_relative_difference"]
    print(f"  median fitted tau {D.text('tau_fit_s', out['median_tau_fit_s'], '{:.6g}')} against the median exact "
          f"net root's {D.text('nutation.tau_net_exact_s', out['median_tau_net_exact_s'], '{:.6g}')}"
          + (f" (relative difference {med:+.2e})" if med is not None else ""))
    print(f"  linear prediction: {out['reference']}")
    from .tdmc import METRICS, PREDICTION
    pct = out["percentiles"]
    # the net root is the loop-only one without passive damping or dampers: print it once
    same = pct.get("nutation.tau_net_exact_s") == pct.get("nutation.tau_exact_s")
    pred = PREDICTION[:1] if same else PREDICTION
    for k in pred + METRICS:
        q = pct.get(k)
        if q is not None:
            print(f"  {D.label(k)}: " + ", ".join(f"p{p} {D.text(k, v, '{:.5g}')}" for p, v in q.items()))
    for r in out["requirements"]:
        print(f"  P(fail) {r['requirement']}: {r['p_fail']:.4%} ({r['failed']} of {out['samples']})")
    for k, worst in out["worst_samples"].items():
        print(f"  {len(worst)} worst samples by {k} (linear prediction beside):")
        for w in worst:
            shown = [a for a in w if a != "index" and a not in PREDICTION]
            beside = ", ".join(f"{a} {D.text(a, w[a], '{:.6g}')}" for a in pred if a in w)
            print("    " + ", ".join(f"{a} {D.text(a, w[a], '{:.6g}')}" for a in shown)
                  + f"; {beside} (sample {w['index']})")
    notes = [(out["fit_failures"], "nutation fits that failed (tau_fit_s is null; such samples fail a tau requirement)"),
             (out["not_settled"], "runs whose cone angle did not settle within the run"),
             (out["incomplete_runs"], "runs that diverged or stopped before the end")]
    for n, what in notes:
        if n:
            print(f"  {n} {what}")
    _print_redraws_and_files(args, out)
    return 0


def _write_run(args, r, figure) -> None:
    """A simulation's ``--csv`` (its columns) and ``--plot`` (``figure(plots)``), committed together or
    not at all."""
    from .output import CsvSink, abort_all, commit_all

    sink, part = None, None
    try:
        if args.csv:
            sink = CsvSink(args.csv)
            sink.write({}, r.columns())
        if args.plot:
            from . import plots
            part = plots.save(figure(plots), args.plot, commit=False, option="--plot")
        commit_all([sink, part])
    except BaseException:
        abort_all([sink, part])
        raise


def cmd_simulate(args) -> int:
    import time
    import warnings

    from .output import dumps
    from .analysis import analyze
    from .config import load
    from .simulate import SimOptions, simulate
    from .units import cli_quantity

    d = load(args.config)
    _check_outputs(args, "csv", "plot")
    if args.scenario is not None and args.nutation_rate is not None:
        raise DualSpinError("does not apply to a scenario: give [acquisition] initial_nutation_rate",
                            "--nutation-rate")
    opt = SimOptions(
        model=args.model,
        duration=cli_quantity(args.duration, "--duration", "time") if args.duration is not None else None,
        nutation_rate=(cli_quantity(args.nutation_rate, "--nutation-rate", "angular_rate")
                       if args.nutation_rate is not None else SimOptions.nutation_rate),
        mode_amplitude=args.mode_amplitude, controller=not args.open_loop,
        rtol=args.rtol, atol=args.atol)
    if args.scenario == "acquisition":
        from .scenario import check
        check(d, opt)          # bad input first, before any compilation
    if opt.model == "nonlinear" and d.vehicle.has_nutation:
        from .core import nonlinear
        from .params import one_point
        from .simulate import _nonlinear_params
        if not nonlinear.is_cached(_nonlinear_params(d, one_point(d.vehicle, d.controller), True)):
            print("dualspin: compiling the nonlinear model (first run after installation only, a few seconds)",
                  file=sys.stderr)
    if args.scenario == "acquisition":
        return _simulate_acquisition(args, d, opt)
    a = analyze(d.vehicle, d.controller, d.name, motor=d.motor, nutation_rate=opt.nutation_rate)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        r = simulate(d, opt, analysis=a)
    wall = time.perf_counter() - t0
    for w in r.warnings:
        print(f"dualspin: warning: {w}", file=sys.stderr)
    _write_run(args, r, lambda plots: plots.transient_figure(r, title=d.name, vehicle=d.vehicle,
                                                            display=_display(args, d)))
    out = r.to_dict()
    out["wall_time_s"] = wall
    if a.motor is not None:
        out["motor"] = a.motor.to_dict()
    if a.nutation:
        nd = a.nutation.to_dict()
        out["analysis"] = {"tau_exact_s": nd["tau_exact_s"], "tau_net_exact_s": nd["tau_net_exact_s"]}
    out.setdefault("analysis", {})["flex_damping_exact"] = [f.exact.damping_ratio for f in a.flex_modes]
    if args.json:
        print(dumps(out))
        return 0
    ref = out["reference"]
    print(f"{d.name}: {out['model']} simulation, {out['duration_s']:.4g} s, {out['samples']} samples, "
          f"{out['steps']} steps, {wall:.2f} s wall")
    print(f"  reference: the {ref['model']}")

    def pct(x):
        return f"{100 * x:+.3g} %" if x is not None else "no relative difference: undamped reference"

    if a.nutation:
        nf = out["nutation_fit"]
        if nf is None or nf["tau_s"] is None:
            why = nf["warning"] if nf else "not fitted"
            print(f"  nutation: not fitted ({why})")
        else:
            print(f"  nutation tau fitted: {nf['tau_s']:.6g} +- {nf['tau_sigma_s']:.2g} s at "
                  f"{nf['frequency_rad_s']:.6g} rad/s; reference {ref['tau_s']:.6g} s at "
                  f"{ref['frequency_rad_s']:.6g} rad/s (fit vs reference {pct(ref['relative_difference'])})")
            if nf["warning"]:
                print(f"    warning: {nf['warning']}")
    for i, f in enumerate(out["flex_fits"]):
        z, w = ref["flex_damping"][i], ref["flex_frequency_rad_s"][i]
        if f is None or f["damping_ratio"] is None:
            print(f"  flex mode {i}: not fitted ({f['warning'] if f else 'no fit'})")
            continue
        print(f"  flex mode {i} damping fitted: {100 * f['damping_ratio']:.4f} +- {100 * f['sigma']:.2g} % at "
              f"{f['frequency_rad_s']:.6g} rad/s; reference {100 * z:.4f} % at {w:.6g} rad/s "
              f"(fit vs reference {pct(ref['flex_relative_difference'][i])})")
        if f["warning"]:
            print(f"    warning: {f['warning']}")
    print(f"  inertial angular momentum drift: {out['momentum_drift']:.2e} (relative)")
    if out["peak_cone_angle_deg"] is not None:
        print(f"  peak nutation cone half-angle: {out['peak_cone_angle_deg']:.4g} deg")
    if d.motor is not None:
        print(f"  motor torque: peak {out['peak_motor_torque_n_m']:.4g} N m, RMS {out['rms_motor_torque_n_m']:.4g} N m; "
              f"saturated {out['saturation_time_s']:.4g} s"
              + (f" (the analysis: the loop asks {out['motor']['demand_n_m']:.4g} N m at the initial nutation)"
                 if out.get("motor") and out["motor"]["demand_n_m"] is not None else ""))
    for name in ("csv", "plot"):
        if getattr(args, name):
            print(f"  wrote {getattr(args, name)}")
    return 0


def _simulate_acquisition(args, d, opt) -> int:
    """``simulate --scenario acquisition``: the despin acquisition, its metrics, CSV and figure."""
    import time
    import warnings

    from .output import dumps
    from .scenario import acquire

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        r = acquire(d, opt)
    wall = time.perf_counter() - t0
    for w in r.warnings:
        print(f"dualspin: warning: {w}", file=sys.stderr)
    _write_run(args, r, lambda plots: plots.acquisition_figure(r, title=d.name))
    out = r.to_dict()
    out["wall_time_s"] = wall
    if args.json:
        print(dumps(out))
        return 0

    def g(x, unit="", fmt=".4g"):
        return "-" if x is None else f"{x:{fmt}}{unit}"

    print(f"{d.name}: despin acquisition, nonlinear model, {out['duration_s']:.4g} s, {out['samples']} samples, "
          f"{out['steps']} steps, {wall:.2f} s wall")
    print(f"  all-spun start: {g(out['initial_spin_rate_rad_s'], ' rad/s')} (spin axis tilted "
          f"{g(out['initial_tilt_deg'], ' deg')} from the payload z axis); rate loop K_r = "
          f"{g(out['rate_gain_n_m_s_rad'], ' N m s/rad')}, motor limit {g(out['torque_limit_n_m'], ' N m')}")
    print(f"  despin time (mean |w_z| over a nutation period < {g(out['handover_rate_rad_s'], ' rad/s')}, hand-over): "
          f"{g(out['despin_time_s'], ' s')}")
    print(f"  peak nutation cone half-angle: {g(out['peak_cone_angle_deg'], ' deg')}; at the end "
          f"{g(out['final_cone_angle_deg'], ' deg')}")
    print(f"  momentum exchanged (rotor): {g(out['momentum_exchanged_n_m_s'], ' N m s')} (rotor "
          f"{g(out['rotor_rate_initial_rad_s'], ' rad/s')} -> {g(out['rotor_rate_final_rad_s'], ' rad/s')})")
    lost = out["pointing_lost_at_s"]
    print(f"  final pointing error (azimuth from the hand-over attitude): {g(out['final_pointing_error_deg'], ' deg')}"
          + (f" (POINTING LOST at {lost:.4g} s: the payload slips round)" if lost is not None else ""))
    print(f"  motor torque: peak {g(out['peak_motor_torque_n_m'], ' N m')}, RMS {g(out['rms_motor_torque_n_m'], ' N m')}; "
          f"saturated {g(out['saturation_time_s'], ' s')}")
    print(f"  inertial angular momentum drift: {out['momentum_drift']:.2e} (relative)"
          + (f"; {out['momentum_note']}" if out["momentum_note"] else ""))
    for name in ("csv", "plot"):
        if getattr(args, name):
            print(f"  wrote {getattr(args, name)}")
    return 0


def cmd_report(args) -> int:
    from .output import write_atomic
    from .params import parameter_kind
    from .config import load
    from .progress import Progress
    from .report import render_html
    from .review import build_review

    d = load(args.config)
    parameter_kind(d, args.locus)          # a bad --locus fails before any work
    out = Path(args.output)
    _check_outputs(args, "output")
    with Progress(10, "report", delay=0.0) as prog:
        review = build_review(d, prog, simulate_model=args.model, locus_key=args.locus)
        text = render_html(review, prog, _display(args, d))
    write_atomic(out, text, "-o")
    print(f"wrote {out} ({len(text) / 1e6:.1f} MB, self-contained)")
    return 0


def cmd_tune(args) -> int:
    import time

    from .textout import tune_table
    from .config import load
    from .design import parse_constraint, parse_free, tune
    from .progress import Progress

    d = load(args.config)
    free = [parse_free(d, f) for f in args.free]
    cons = [parse_constraint(c) for c in args.constraint or []]
    _check_outputs(args, "output")
    t0 = time.perf_counter()
    over = [parse_free(d, o, "--over") for o in args.over or []]
    with Progress(args.maxiter, "tune (global search)") as prog:
        r = tune(d, free, args.objective, cons, seed=args.seed, maxiter=args.maxiter, progress=prog, over=over)
    if args.json:
        from .config import design_from_dict
        from .design import result_dict
        from .output import dumps
        print(dumps(result_dict(r, d, design_from_dict(r.raw, d.source))))
    else:
        _design_warnings(d)
        print(f"{d.name}: tuned {', '.join(f.key for f in free)} for '{args.objective}' "
              f"({r.evaluations} designs evaluated, {time.perf_counter() - t0:.1f} s)")
        print(tune_table(d, r))
        if over:
            print("  worst case (after) at " + ", ".join(f"{k} = {v:.6g}" for k, v in r.after.worst_case().items())
                  + " (SI)")
    return _write_design(r, d, r.raw, args.output, f"# tuned by dualspin tune from {d.source}", "--constraint", args.json)


def _design_warnings(d) -> None:
    from .design import design_warnings
    for w in design_warnings(d):
        print(f"dualspin: warning: {w}", file=sys.stderr)


def _write_design(r, before, raw: dict, output, header: str, key: str, json_out: bool = False) -> int:
    """Refuse an infeasible result (the best found is already printed), else write the configuration:
    the input file with the changed values replaced, its comments, order and units kept."""
    from .config import source_text, to_toml, updated_toml
    from .output import write_atomic

    if not r.feasible:
        raise DualSpinError("no design meets the constraints; best found above: " + "; ".join(r.failed_constraints()),
                            key)
    if output:
        text = source_text(before)
        body = updated_toml(text, before.raw, raw) if text is not None else to_toml(raw)
        write_atomic(Path(output), header + "\n" + body, "-o")
        print(f"  wrote {output}", file=sys.stderr if json_out else sys.stdout)   # stdout stays one JSON document
    return 0


def cmd_notch(args) -> int:
    from .output import dumps
    from .textout import notch_table
    from .config import load
    from .design import design_notch, parse_constraint, parse_free, result_dict, stable_bands
    from .progress import Progress
    from .units import cli_quantity

    d = load(args.config)
    parts = args.band.split(":")
    if len(parts) != 2:
        raise DualSpinError(f"--band {args.band[:40]!r}: expected LO:HI, e.g. 10Hz:30Hz", "--band")
    lo, hi = (cli_quantity(x.strip(), "--band", "frequency") for x in parts)
    if not 0 < lo < hi:
        raise DualSpinError(f"--band {args.band[:40]!r}: needs 0 < LO < HI (got {lo:g} Hz to {hi:g} Hz)", "--band")
    for name in ("crossover_ratio", "attenuation", "max_hf_gain"):
        x = getattr(args, name)
        if not (math.isfinite(x) and (x > 1 if name == "crossover_ratio" else 0 <= x <= 200)):
            raise DualSpinError(f"must be {'above 1' if name == 'crossover_ratio' else 'from 0 to 200 dB'}, "
                                f"got {x:g}", "--" + name.replace("_", "-"))
    cons = [parse_constraint(c) for c in args.constraint or []]
    if not 0 <= args.mode < len(d.vehicle.flex_modes):
        raise DualSpinError(f"no flexible mode {args.mode}; the configuration has {len(d.vehicle.flex_modes)}",
                            "--mode")
    over = [parse_free(d, o, "--over") for o in args.over or []]
    loop_free = [parse_free(d, f) for f in args.free or []]
    _check_outputs(args, "output")
    f_lo, f_hi = min(lo / 3, 1.0), max(3 * hi, 100.0)
    with Progress(40, "notch (global search)") as prog:
        n = design_notch(d, args.mode, (lo, hi), cons, seed=args.seed, family=args.family,
                         crossover_ratio=args.crossover_ratio, max_hf_gain_db=args.max_hf_gain,
                         attenuation_db=args.attenuation, progress=prog, over=over, loop_free=loop_free)
    if args.json:
        print(dumps(result_dict(n.tune, d, n.design, n)))
    else:
        _design_warnings(d)
        before = stable_bands(d, args.mode, f_lo, f_hi)
        after = stable_bands(n.design, args.mode, f_lo, f_hi)
        print(notch_table(d, n, before, after))
        for h in n.hints:
            print(f"  hint: {h}")
    return _write_design(n.tune, d, n.design.raw, args.output, f"# notch designed by dualspin notch from {d.source}",
                         "--band", args.json)


def _nutation_rate(args) -> float:
    """``--nutation-rate`` (rad/s; units accepted), default DEFAULT_NUTATION_RATE."""
    from .analysis import DEFAULT_NUTATION_RATE
    from .units import cli_quantity

    if getattr(args, "nutation_rate", None) is None:
        return DEFAULT_NUTATION_RATE
    return cli_quantity(args.nutation_rate, "--nutation-rate", "angular_rate")


def cmd_analyze(args) -> int:
    from .output import dumps
    from .analysis import analyze
    from .config import load
    from .textout import analysis_text

    from .hardware import linear_equivalent

    d = load(args.config)
    _note_kernel_compile(1, len(d.vehicle.flex_modes) + d.vehicle.has_nutation)
    a = analyze(d.vehicle, d.controller, d.name, motor=d.motor, nutation_rate=_nutation_rate(args))
    out = a.to_dict()
    # the analysis is of G(s) as configured; what of the real parts is linear enters simulate's reference
    left = linear_equivalent(d.controller, d.motor, d.sensor)[1]
    if args.json:
        if out.get("motor") is not None:
            out["motor"]["not_in_this_analysis"] = left
        print(dumps(out))
        return 0
    print(analysis_text(a, _display(args, d)))
    if left:
        print(f"  note: this analysis is of the configured G(s); {' and '.join(left)} are not in it "
              "(simulate's reference root adds them)")
    return 0


REPRODUCE_FILES = tuple(f"{n}.{e}" for n in ("fig3", "fig6", "fig7", "fig9", "fig10") for e in ("png", "svg")) \
    + ("table.md", "table.json")


def cmd_reproduce(args) -> int:
    from .output import StagedDir, dumps, save_figure, write_atomic
    from .paper import reproduce

    # written into a staging folder beside DIR and swapped in at the end: DIR holds the old set
    # of files or the new one, never a mix (validated, and refused if it holds other files, first)
    stage = StagedDir(args.out, REPRODUCE_FILES, "--out") if args.out else None
    try:
        rep = reproduce()
        if stage:
            from . import plots

            for name, fig in plots.paper_figures(rep).items():
                save_figure(fig, stage.file(f"{name}.svg"), option="--out")
                plots.save(fig, stage.file(f"{name}.png"), option="--out")
            write_atomic(stage.file("table.md"), rep.to_markdown(), "--out")
            write_atomic(stage.file("table.json"), dumps(rep.to_dict()) + "\n", "--out")
            stage.commit()
    except BaseException:
        if stage:
            stage.abort()
        raise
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
    a.add_argument("--json", action="store_true", help="print the JSON object (docs/reference.md)")
    a.add_argument("--nutation-rate", metavar="RATE", help="initial transverse rate of the motor saturation "
                   "check with a [motor] table (default 0.005 rad/s, as simulate)")
    _units_arg(a)
    a.set_defaults(func=cmd_analyze)

    r = sub.add_parser("reproduce", help="the paper's examples: table of paper vs computed",
                       description="Reproduce every number the paper publishes: paper, published "
                                   "formula, corrected formula, exact root.")
    r.add_argument("--out", metavar="DIR", type=_path("--out"), help="also write the figures (fig3, fig6, fig7, fig9, fig10 as "
                                                 "PNG and SVG) and table.md, table.json into DIR")
    r.add_argument("--json", action="store_true", help="print the table as JSON")
    r.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("sweep", help="grid over any config parameters (closed form, --exact roots)",
                       description="Sweep a full grid over dotted config keys; the first key varies fastest. "
                                   "Reports stability boundaries along the first key.")
    s.add_argument("config", metavar="CONFIG")
    s.add_argument("--vary", action="append", required=True, metavar="KEY=START:STOP:N",
                   help="dotted key and range with units, e.g. vehicle.spin_rate=20rpm:120rpm:101 "
                        "(append :log for log spacing); repeat for a grid")
    s.add_argument("--exact", action="store_true", help="also solve the exact closed-loop roots")
    s.add_argument("--csv", metavar="F", type=_path("--csv"), help="write every point to F (streamed)")
    s.add_argument("--out", metavar="F.parquet", type=_path("--out"),
                   help="write every point to the Apache Parquet file F.parquet (streamed; SI values, "
                        "units and labels in the column metadata; docs/reference.md)")
    s.add_argument("--json", action="store_true", help="print {keys, points, boundaries}")
    s.add_argument("--plot", metavar="F", type=_path("--plot"), help="draw the result against the first key (PNG/SVG/PDF)")
    s.add_argument("--y", metavar="COLUMN", help="result column to plot (default: nutation tau or mode damping)")
    _parallel_args(s)
    _units_arg(s)
    _keys_epilog(s)
    s.set_defaults(func=cmd_sweep)

    sm = sub.add_parser("simulate", help="time simulation (linear or nonlinear) and the fitted decay",
                        description="Simulate a nutation transient (dual-spin) or a modal transient, fit each "
                                    "mode on its own coordinate at its own frequency, and compare with the "
                                    "exact root of the model simulated (net continuous, z-domain for a "
                                    "sampled loop, open-loop with --open-loop).")
    sm.add_argument("config", metavar="CONFIG")
    sm.add_argument("--model", choices=["linear", "nonlinear"], default="nonlinear")
    sm.add_argument("--duration", metavar="S", help="simulated time, e.g. 900 or '15 min' (default 900 s "
                                                  "with nutation, about 12 decay times otherwise)")
    sm.add_argument("--nutation-rate", metavar="RATE", help="initial transverse rate (default 0.005 rad/s)")
    sm.add_argument("--mode-amplitude", type=_finite_float("--mode-amplitude"), default=1e-3, metavar="Q",
                    help="initial modal coordinate of every flexible mode (default 1e-3)")
    sm.add_argument("--open-loop", action="store_true", help="despin controller off")
    sm.add_argument("--rtol", type=_finite_float("--rtol"), default=1e-10, help="nonlinear integrator relative tolerance")
    sm.add_argument("--atol", type=_finite_float("--atol"), default=1e-13, help="nonlinear integrator absolute tolerance")
    sm.add_argument("--json", action="store_true", help="print the JSON result")
    sm.add_argument("--csv", metavar="F", type=_path("--csv"), help="write the time histories to F")
    sm.add_argument("--plot", metavar="F", type=_path("--plot"), help="draw the time histories (PNG/SVG/PDF)")
    sm.add_argument("--scenario", choices=["acquisition"], default=None,
                    help="a whole manoeuvre instead of a nutation transient: 'acquisition' starts all-spun, "
                         "despins the payload under motor.torque_limit with a rate loop and hands over to the "
                         "pointing loop ([acquisition] settings; default duration: the despin estimate + 600 s)")
    _units_arg(sm)
    sm.set_defaults(func=cmd_simulate)

    rp = sub.add_parser("report", help="one self-contained HTML design report with plots",
                        description="Write a self-contained HTML report: verdicts, tables, Figs. 3/6/9-style "
                                    "plots, Bode/Nichols, root locus, time response, inputs.")
    rp.add_argument("config", metavar="CONFIG")
    rp.add_argument("-o", "--output", required=True, type=_path("-o"), metavar="report.html")
    rp.add_argument("--model", choices=["linear", "nonlinear"], default="linear",
                    help="model for the time response (default linear)")
    rp.add_argument("--locus", default="controller.gain", metavar="KEY",
                    help="parameter of the root locus, 0.1x to 10x nominal (default controller.gain; e.g. "
                         "vehicle.spin_rate, vehicle.Ixz_payload)")
    _units_arg(rp)
    rp.set_defaults(func=cmd_report)

    tu = sub.add_parser("tune", help="automatic loop tuning (global then local search, exact roots)",
                        description="Tune free config keys for an objective under loop constraints.")
    tu.add_argument("config", metavar="CONFIG")
    tu.add_argument("--free", action="append", required=True, metavar="KEY=LO:HI",
                    help="a free key and its range with units (a bare gain range is in the file's unit)")
    tu.add_argument("--objective", choices=["nutation", "flex", "all"], default="nutation")
    tu.add_argument("--constraint", action="append", metavar="C",
                    help="phase_margin>=30deg, gain_margin>=6dB, crossover<=2rad/s, stable_band=10Hz:40Hz, "
                         "spin_rate=60rpm:80rpm (repeatable). Without a crossover constraint the crossover is "
                         "kept at most 0.5 x the nutation frequency |s_o| and 0.5 x the lowest flexible mode's")
    tu.add_argument("-o", "--output", metavar="tuned.toml", type=_path("-o"), help="write the tuned configuration")
    tu.add_argument("--seed", type=_seed("--seed"), default=0)
    tu.add_argument("--maxiter", type=_positive_int("--maxiter"), default=60, help="global-search generations")
    tu.add_argument("--json", action="store_true", help="print the whole result as JSON")
    tu.add_argument("--over", action="append", metavar="KEY=LO:HI",
                    help="an uncertain key and its range with units (repeatable): the objective and every "
                         "constraint hold at the worst of the box's corners and 4 interior points")
    _units_arg(tu)
    _keys_epilog(tu)
    tu.set_defaults(func=cmd_tune)

    no = sub.add_parser("notch", help="design a notch stage that damps one mode over a frequency band",
                        description="Add a stage from a family an engineer recognises, tuned for the worst net "
                                    "damping of the mode over the band, keeping the loop: phase margin >= 30 deg "
                                    "at every crossover, gain margin >= 6 dB up and down, no more gain crossovers "
                                    "than the original loop, the crossover within --crossover-ratio of the "
                                    "original's.")
    no.add_argument("config", metavar="CONFIG")
    no.add_argument("--mode", type=int, default=0, metavar="I", help="flexible mode index (default 0)")
    no.add_argument("--band", required=True, metavar="LO:HI", help="mode frequency band, e.g. 10Hz:30Hz")
    no.add_argument("--family", choices=["phase", "gain", "leadlag"], default="phase",
                    help="phase: a notch (zeros and poles at one frequency, zeros less damped; gain 1 at 0 and "
                         "infinity) placed for its phase (default); gain: a notch inside the band attenuating it "
                         "by --attenuation; leadlag: a general biquad, adding at most --max-hf-gain above the band")
    no.add_argument("--crossover-ratio", type=float, default=1.25, metavar="R",
                    help="keep the crossover within R of the original's, both ways (default 1.25)")
    no.add_argument("--attenuation", type=float, default=6.0, metavar="DB",
                    help="gain family: least attenuation across the band, dB (default 6)")
    no.add_argument("--max-hf-gain", type=float, default=6.0, metavar="DB",
                    help="leadlag family, and any family with --free: most gain the stage (and the retuned "
                         "loop) may add above the band, dB (default 6)")
    no.add_argument("--constraint", action="append", metavar="C",
                    help="loop constraints replacing the default margins (phase_margin>=30deg, gain_margin>=6dB)")
    no.add_argument("-o", "--output", metavar="F", type=_path("-o"), help="write the configuration with the notch")
    no.add_argument("--json", action="store_true", help="print the whole result as JSON")
    no.add_argument("--over", action="append", metavar="KEY=LO:HI",
                    help="an uncertain key and its range with units (repeatable): the objective and every "
                         "constraint hold at the worst of the box's corners and 4 interior points")
    no.add_argument("--free", action="append", metavar="KEY=LO:HI",
                    help="a key of the loop tuned together with the stage (repeatable), e.g. "
                         "controller.stages.2.omega=10rad/s:40rad/s when a low-pass inside the band lags the "
                         "loop there more than a notch can undo (notch names such stages when it fails)")
    no.add_argument("--seed", type=_seed("--seed"), default=0)
    _units_arg(no)
    _keys_epilog(no)
    no.set_defaults(func=cmd_notch)

    m = sub.add_parser("montecarlo", help="dispersed parameters: P(unstable), percentiles, worst cases",
                       description="Monte Carlo over dispersed config keys, reproducible with --seed.")
    m.add_argument("config", metavar="CONFIG")
    m.add_argument("--samples", type=_positive_int("--samples"), required=True, metavar="N")
    m.add_argument("--disperse", action="append", required=True, metavar="KEY=DIST",
                   help="KEY=normal(MEAN,SD) or KEY=uniform(LO,HI), with units; repeat for more keys")
    m.add_argument("--seed", type=_seed("--seed"), default=0, help="random seed (default 0)")
    m.add_argument("--closed-form", action="store_true", help="closed forms only (no exact roots)")
    m.add_argument("--json", action="store_true", help="print the JSON summary")
    m.add_argument("--csv", metavar="F", type=_path("--csv"),
                   help="write every sample (drawn parameters and results) to F (streamed)")
    m.add_argument("--out", metavar="F.parquet", type=_path("--out"),
                   help="write every sample to the Apache Parquet file F.parquet (streamed; SI values, "
                        "units and labels in the column metadata; docs/reference.md)")
    m.add_argument("--simulate", choices=["linear", "nonlinear"],
                   help="time-domain Monte Carlo: also simulate every sample (linear closed loop, or the "
                        "nonlinear model with [motor] and [sensor]) and report fitted tau, cone angle, motor "
                        "torque, saturation and settling per sample; --chunk then defaults to 64 and --workers counts "
                        "worker processes (docs/time-domain-monte-carlo.md)")
    m.add_argument("--duration", metavar="S", help="with --simulate: simulated time per sample, e.g. 900 or "
                                                   "'15 min' (default 900 s)")
    m.add_argument("--require", action="append", metavar="EXPR",
                   help="with --simulate: a requirement whose P(fail) is reported, METRIC OP VALUE [at TIME], "
                        "e.g. 'cone_angle_deg<=0.1 at 600s', 'tau_fit_s<=300', 'peak_motor_torque_n_m<0.5'; "
                        "repeat for more")
    m.add_argument("--settle-cone", metavar="DEG",
                   help="with --simulate: the cone angle the settling time is measured to (deg; default 10 %% "
                        "of each sample's initial cone angle)")
    m.add_argument("--rtol", type=_finite_float("--rtol"), default=None,
                   help="with --simulate nonlinear: integrator relative tolerance (default 1e-7)")
    m.add_argument("--atol", type=_finite_float("--atol"), default=None,
                   help="with --simulate nonlinear: integrator absolute tolerance (default 1e-10)")
    m.add_argument("--samples-per-period", type=_positive_int("--samples-per-period"), default=None, metavar="N",
                   help="with --simulate: output samples per period of the fastest mode (default 8)")
    _parallel_args(m)
    m.set_defaults(chunk=None)       # 65536 for the analysis, 64 with --simulate (cmd_montecarlo)
    _units_arg(m)
    _keys_epilog(m)
    m.set_defaults(func=cmd_montecarlo)
    return p


def _keys_epilog(p) -> None:
    import argparse

    from .display import keys_help

    p.epilog = keys_help()
    p.formatter_class = argparse.RawDescriptionHelpFormatter


def _units_arg(p) -> None:
    p.add_argument("--units", choices=["input", "si", "imperial"], default="input",
                   help="display units: input (each key in the unit the configuration or command line gave it; "
                        "results in the input's unit system, the default), si or imperial")


def _display(args, d, axes=()):
    """The :class:`dualspin.display.Display` of a command: ``--units``, the file's units, and the units
    the command line gave swept keys."""
    from .display import Display

    return Display(d.raw, getattr(args, "units", "input"), {a.key: a.unit for a in axes if a.unit})


def _parallel_args(p) -> None:
    from .parallel import CHUNK

    p.add_argument("--chunk", type=_positive_int("--chunk"), default=CHUNK, metavar="N",
                   help=f"points per chunk (default {CHUNK})")
    p.add_argument("--workers", type=_positive_int("--workers"), default=None, metavar="N",
                   help="threads (default: all cores)")
    p.add_argument("--dask", metavar="ADDRESS", help="run on a Dask cluster (scheduler address, or 'local')")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C so every temporary file is removed on the way out."""


def _on_sigterm(signum, frame):
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_IGN)   # a second SIGTERM must not cut the clean-up short
    raise Terminated()


@contextlib.contextmanager
def _signals():
    """SIGTERM handled like SIGINT while the command runs (the previous handlers restored after, so an
    in-process caller keeps its own); a no-op outside the main thread, where handlers cannot be set."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _on_sigterm)
    old_int = None
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:   # an ignored Ctrl-C stays ignored
        old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
        if old_int is not None:
            signal.signal(signal.SIGINT, old_int)


def main(argv=None) -> int:
    with _signals():   # first, before the heavy imports of the commands
        try:
            return _main(argv)
        except KeyboardInterrupt as e:
            print("dualspin: interrupted", file=sys.stderr)
            return 143 if isinstance(e, Terminated) else 130


_PARSER: list = []


def _parser() -> argparse.ArgumentParser:
    """:func:`build_parser`, built once per process (parsing does not change it; building it takes
    longer than most error paths)."""
    if not _PARSER:
        _PARSER.append(build_parser())
    return _PARSER[0]


def _main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except DualSpinError as e:
        print(f"dualspin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:          # output piped into `head` and the like: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as e:  # a bug, not bad input: one line, traceback on request
        if os.environ.get("DUALSPIN_DEBUG"):
            raise
        print(f"dualspin: internal error: {type(e).__name__}: {e} "
              "(set DUALSPIN_DEBUG=1 for a traceback; please report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
