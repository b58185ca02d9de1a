"""All matplotlib: functions take result objects and return figures; no analysis inside (only what a
figure derives to draw: envelopes, the nutation cone angle from the simulated rates and momentum).

Names and units come from :mod:`dualspin.display` (``display=``: a :class:`~dualspin.display.Display`,
default SI); sweep figures mark the design (``design_point=``: {key: SI value}, e.g.
:func:`dualspin.params.design_parameters`)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import matplotlib.colors as mcolors  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from .display import Display, entry  # noqa: E402

UNSTABLE = "tab:red"            # unstable regions: light red
UNSTABLE_ALPHA = 0.13
DESIGN = {"marker": "D", "ms": 8, "mfc": "gold", "mec": "k", "mew": 1.0, "ls": "none", "zorder": 6}


def _display(display) -> Display:
    """The :class:`~dualspin.display.Display` a figure uses: the caller's, else SI."""
    return display if display is not None else Display(system="si")


def _label(D: Display, key: str) -> str:
    """The axis label of ``key`` from the registry (the key itself for a name it does not know)."""
    try:
        return D.label(key)
    except KeyError:
        return key


def _scale(D: Display, key: str) -> float:
    """Display value per SI unit of ``key`` (every display unit is linear in SI)."""
    try:
        return D.value(key, 1.0)
    except KeyError:
        return 1.0


def _text(D: Display, key: str, si: float) -> str:
    try:
        return D.text(key, si)
    except KeyError:
        return f"{si:.4g}"


def _name(key: str) -> str:
    """The registry's label of ``key`` without unit (``nutation net damping ratio ζ_net, exact``)."""
    try:
        return entry(key).label
    except KeyError:
        return key


def _symbol(key: str) -> str:
    """The short name of an input key for a legend (its symbol, else its label)."""
    try:
        e = entry(key)
    except KeyError:
        return key
    return e.symbol or e.label


def _is_time(col: str) -> bool:
    try:
        return entry(col).kind == "s"
    except KeyError:
        return col.endswith("_s")


def _mode(col: str) -> str:
    """The mode prefix of a result column: ``nutation`` or ``flex_modes.i``."""
    return col.rsplit(".", 1)[0]


def default_y(result) -> str:
    """The result a sweep plot shows by default: the net damping ratio (exact root when the sweep has
    it, else the closed form) of nutation, else of the first flexible mode. Unlike tau it stays finite
    where the mode changes stability."""
    which = "exact" if result.exact else "closed_form"
    for mode in ("nutation", "flex_modes.0"):
        for col in (f"{mode}.damping_ratio_net_{which}", f"{mode}.damping_ratio_{which}"):
            if col in result.columns:
                return col
    return f"flex_modes.0.damping_ratio_{which}"


def _twin(y: str) -> str:
    """The damping-ratio column whose zero crossing is a boundary of ``y``."""
    if ".tau_" in y and y.endswith("_s"):
        return y.replace(".tau_", ".damping_ratio_")[:-2]
    return y


def _unstable(columns: dict, y: str, n: int) -> np.ndarray:
    """Points where the mode of column ``y`` is unstable: its net exact damping ratio < 0, or its
    ``stable`` column false (all False for a column of no mode)."""
    mode = _mode(y)
    bad = np.zeros(n, bool)
    z = columns.get(f"{mode}.damping_ratio_net_exact")
    if z is not None:
        bad |= np.asarray(z, float) < 0
    s = columns.get(f"{mode}.stable")
    if s is not None:
        bad |= ~np.asarray(s, bool)
    return bad


def _stability_margin(columns: dict, y: str):
    """The column whose sign decides the stability of ``y``'s mode (net damping), or None."""
    mode = _mode(y)
    for c in (f"{mode}.damping_ratio_net_exact", f"{mode}.damping_ratio_net_closed_form"):
        if c in columns:
            return np.asarray(columns[c], float)
    return None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of each run of True in ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1))


def _edge(x, z, i: int, j: int) -> float:
    """Where the stability changes between neighbouring points i and j: the zero of ``z`` interpolated
    linearly when it changes sign there, else halfway."""
    if z is not None and np.isfinite(z[i]) and np.isfinite(z[j]) and z[i] * z[j] < 0:
        return float(x[i] + (x[j] - x[i]) * z[i] / (z[i] - z[j]))
    return float(0.5 * (x[i] + x[j]))


def _shade_unstable(ax, x, bad, z) -> bool:
    """Light red spans over the unstable runs of ``bad`` along ascending ``x``; True if any."""
    for a, b in _runs(bad):
        lo = x[a] if a == 0 else _edge(x, z, a - 1, a)
        hi = x[b] if b == len(x) - 1 else _edge(x, z, b, b + 1)
        ax.axvspan(lo, hi, color=UNSTABLE, alpha=UNSTABLE_ALPHA, lw=0, zorder=0)
    return bool(bad.any())


def _broken(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``y`` with a gap (NaN) where it changes sign between neighbours (tau's pole), and the indices
    before each gap: no line is drawn through the pole."""
    y = np.asarray(y, float).copy()
    flip = np.nonzero(y[:-1] * y[1:] < 0)[0]
    return np.insert(y, flip + 1, np.nan), flip


def _with_gaps(x, y, time: bool):
    if not time:
        return x, y
    yb, flip = _broken(y)
    return np.insert(np.asarray(x, float), flip + 1, np.nan), yb


def _y_scale(ax, values, time: bool) -> None:
    """Logarithmic y for a positive result spanning decades; symmetric-log for a time constant of
    either sign (its linear band below the smallest magnitude plotted, so every point is on a log part)."""
    v = np.asarray(values, float)
    fin = v[np.isfinite(v)]
    if not fin.size:
        return
    if fin.min() > 0 and fin.max() > 100 * fin.min():
        ax.set_yscale("log")
    elif time and fin.min() <= 0:
        mag = np.abs(fin[fin != 0])
        lt = 10.0 ** math.floor(math.log10(mag.min())) if mag.size else 1.0
        ax.set_yscale("symlog", linthresh=lt, linscale=0.4)


def _design_x(design_point, key):
    """The design's own value of ``key`` (SI) from ``design_point`` ({key: SI value}), or None."""
    if not design_point or key not in design_point or design_point[key] is None:
        return None
    x = float(design_point[key])
    return x if math.isfinite(x) else None


def _inside(v: float, values) -> bool:
    lo, hi = float(np.min(values)), float(np.max(values))
    pad = 1e-9 * max(abs(lo), abs(hi), 1e-300)
    return lo - pad <= v <= hi + pad


def _mark_design_x(ax, D, key, x_si, fx, xs, ys, handles) -> None:
    """The design point of a curve plot: a vertical line at the design's value of ``key`` and a marker
    on the curve (``xs``/``ys`` displayed, ascending, None: line only)."""
    label = f"design: {_text(D, key, x_si)}"
    if not _inside(x_si * fx, xs):
        handles.append(Line2D([], [], ls="none", label=f"{label} (outside the sweep)"))
        return
    xd = x_si * fx
    ax.axvline(xd, color="0.15", ls="-.", lw=0.9, zorder=5)
    ok = np.isfinite(ys) if ys is not None else None
    if ys is not None and ok.sum() >= 2:
        ax.plot([xd], [float(np.interp(xd, xs[ok], ys[ok]))], **DESIGN)
        handles.append(Line2D([], [], color="0.15", ls="-.", lw=0.9, label=label, **{k: v for k, v in DESIGN.items()
                                                                              if k not in ("ls", "zorder")}))
    else:
        handles.append(Line2D([], [], color="0.15", ls="-.", lw=0.9, label=label))


def sweep_figure(result, y: str | None = None, title: str | None = None, extra=(), *, display=None,
                 design_point: dict | None = None, kind: str = "auto"):
    """A sweep's result ``y`` (default :func:`default_y`: the net damping ratio in %) against its first
    key, one curve per value of the second key (further keys at their first value); ``extra`` columns
    dashed beside y (one-key sweeps). A time constant is drawn on a symmetric-log axis, broken at its
    pole. Unstable regions of y's mode shaded light red (one curve) or highlighted on each curve; the
    design point (``design_point``: {key: SI value}, e.g. :func:`dualspin.params.design_parameters`)
    marked with a vertical line; labels and units from ``display`` (a :class:`~dualspin.display.Display`,
    default SI).

    A sweep over exactly two keys of more than two points each is a map (:func:`sweep_map_figure`);
    ``kind="curves"`` keeps the curves, ``kind="map"`` asks for the map."""
    if kind not in ("auto", "curves", "map"):
        raise ValueError(f"kind must be auto, curves or map, got {kind!r}")
    if kind == "map" or (kind == "auto" and len(result.axes) == 2 and all(a.n > 2 for a in result.axes)):
        return sweep_map_figure(result, y, title, display=display, design_point=design_point)
    D = _display(display)
    y = y or default_y(result)
    if y not in result.columns:
        raise KeyError(y)
    ax0 = result.axes[0]
    fx, fy = _scale(D, ax0.key), _scale(D, y)
    x = np.asarray(ax0.values, float) * fx
    order = np.argsort(x, kind="stable")
    xs = x[order]
    time = _is_time(y)
    total = len(np.asarray(result.columns[y]))
    data = np.asarray(result.columns[y], float).reshape(-1, ax0.n)   # one row per other-key combination
    bad = _unstable(result.columns, y, total).reshape(-1, ax0.n)
    zc = _stability_margin(result.columns, y)
    zc = None if zc is None else zc.reshape(-1, ax0.n)
    fig, ax = plt.subplots(figsize=(7.5, 4.8), layout="constrained")
    handles = []
    x_d = _design_x(design_point, ax0.key)
    shown = []
    if len(result.axes) > 1:
        ax1 = result.axes[1]
        n1 = ax1.n
        many = n1 > 8
        cmap = plt.get_cmap("viridis")
        v1 = np.asarray(ax1.values, float)
        d1 = _design_x(design_point, ax1.key)
        j_design = None
        if d1 is not None:
            close = np.nonzero(np.abs(v1 - d1) <= 1e-9 * max(abs(d1), 1e-300))[0]
            j_design = int(close[0]) if close.size else None
        any_bad = False
        for j in range(n1):
            yy = data[j][order] * fy
            color = cmap(j / max(n1 - 1, 1)) if many else f"C{j % 10}"
            ax.plot(*_with_gaps(xs, yy, time), color=color, lw=1.4,
                    label=None if many else f"{_symbol(ax1.key)} = {_text(D, ax1.key, v1[j])}")
            b = bad[j][order]
            if b.any():
                any_bad = True
                ax.plot(*_with_gaps(xs, np.where(b, yy, np.nan), time), color=UNSTABLE, lw=7, alpha=0.28,
                        solid_capstyle="butt", zorder=1)
            shown.append(yy)
        if many:
            sm = plt.cm.ScalarMappable(cmap=cmap, norm=mcolors.Normalize(v1.min() * _scale(D, ax1.key),
                                                                         v1.max() * _scale(D, ax1.key)))
            fig.colorbar(sm, ax=ax, label=_label(D, ax1.key))
        if any_bad:
            handles.append(Line2D([], [], color=UNSTABLE, lw=7, alpha=0.28, label="unstable (net)"))
        if x_d is not None:
            _mark_design_x(ax, D, ax0.key, x_d, fx, xs, None if j_design is None else data[j_design][order] * fy,
                           handles)
        rest = [a for a in result.axes[2:]]
        if rest:
            ax.text(0.01, 0.01, "at " + ", ".join(f"{_name(a.key)} = {_text(D, a.key, float(a.values[0]))}"
                                                 for a in rest),
                    transform=ax.transAxes, fontsize=7, color="0.3", **_PLAIN)
        curve_handles, _ = ax.get_legend_handles_labels()
        legend_title = _name(ax1.key) if not many else None
    else:
        yy = data[0][order] * fy
        shown.append(yy)
        ax.plot(*_with_gaps(xs, yy, time), color="C0", lw=1.7, label=_name(y))
        for k, col in enumerate(extra):
            ye = np.asarray(result.columns[col], float)[order] * _scale(D, col)
            ax.plot(*_with_gaps(xs, ye, _is_time(col)), color=f"C{k + 1}", ls="--", lw=1.1, label=_name(col))
            shown.append(ye)
        if _shade_unstable(ax, xs, bad[0][order], None if zc is None else zc[0][order]):
            handles.append(Patch(color=UNSTABLE, alpha=UNSTABLE_ALPHA * 2, label="unstable (net damping < 0)"))
        crossings = sorted(b["crossing"] for b in result.boundaries if b["result"] == _twin(y) and not b["at"])
        for xb in crossings:
            ax.axvline(xb * fx, color="0.35", ls="--", lw=0.8)
        if crossings:
            handles.append(Line2D([], [], color="0.35", ls="--", lw=0.8, label=(
                f"{_symbol(_twin(y)) or 'damping'} = 0 at " + ", ".join(_text(D, ax0.key, xb) for xb in crossings[:6])
                + (f" (+{len(crossings) - 6})" if len(crossings) > 6 else ""))))
        if x_d is not None:
            _mark_design_x(ax, D, ax0.key, x_d, fx, xs, yy, handles)
        curve_handles, _ = ax.get_legend_handles_labels()
        legend_title = None
    _y_scale(ax, np.concatenate(shown) if shown else data, time)
    if ("damping_ratio" in y or time) and ax.get_yscale() != "log":
        ax.axhline(0.0, color="0.5", lw=0.6)
    if getattr(ax0, "log", False) and xs.min() > 0:
        ax.set_xscale("log")
    ax.set_xlabel(_label(D, ax0.key), **_PLAIN)
    ax.set_ylabel(_label(D, y), **_PLAIN)
    ax.grid(True, which="major", alpha=0.3)
    if ax.get_yscale() != "linear":
        ax.grid(True, which="minor", axis="y", alpha=0.1)
    hs = curve_handles + handles
    if hs:
        ax.legend(handles=hs, fontsize=8, ncol=2 if len(hs) > 7 else 1, title=legend_title, title_fontsize=8)
    if title:
        _set_title(ax, title, fontsize=10)
    return fig


def _map_levels(lo: float, hi: float) -> np.ndarray:
    """Filled-contour levels of a map from ``lo`` to ``hi``: nice steps, chosen on each side of 0
    separately when the data change sign (so both the stable and the unstable side are resolved)."""
    steps = [1, 2, 2.5, 5, 10]
    if lo < 0 < hi:
        neg = MaxNLocator(nbins=7, steps=steps).tick_values(lo, 0.0)
        pos = MaxNLocator(nbins=7, steps=steps).tick_values(0.0, hi)
        return np.concatenate([neg[neg < 0], [0.0], pos[pos > 0]])
    return MaxNLocator(nbins=14, steps=steps).tick_values(lo, hi)


def _fine_levels(Z, levels) -> np.ndarray:
    """1-2-5 levels inside the positive (stable) filled band nearest 0 when the data span decades
    there (a damping ratio from 1e-5 % to 0.4 %: the design may sit in that first band), at most 6; the
    unstable side is hatched, its fine structure left out."""
    out = []
    for sign in (1.0,):
        v = sign * Z[np.isfinite(Z) & (sign * Z > 0)]
        edge = [sign * x for x in levels if sign * x > 0]
        if not v.size or not edge:
            continue
        first = min(edge)
        lo = max(float(v.min()), first * 1e-3)
        if first / lo < 20:
            continue
        cand = [m * 10.0 ** k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(first)) + 1)
                for m in (1, 2, 5)]
        cand = [c for c in cand if lo <= c < first * 0.99]
        out += [sign * c for c in cand[-6:]]
    return np.array(sorted(out))


def sweep_map_figure(result, y: str | None = None, title: str | None = None, display=None,
                     design_point: dict | None = None):
    """Stability map of a two-key sweep: filled contours of ``y`` (default :func:`default_y`, the net
    damping ratio in %; a time constant is mapped by its damping ratio, finite where tau has its pole)
    over the two keys, a diverging colormap centred on 0 (red: unstable), the zero contour drawn as the
    stability boundary, unstable points hatched, and the design point (``design_point``: {key: SI
    value}) marked."""
    D = _display(display)
    y = y or default_y(result)
    if y not in result.columns:
        raise KeyError(y)
    col = _twin(y) if _is_time(y) and _twin(y) in result.columns else y
    if len(result.axes) != 2:
        raise ValueError(f"a stability map needs a sweep over two keys, got {len(result.axes)}")
    a0, a1 = result.axes
    f0, f1 = _scale(D, a0.key), _scale(D, a1.key)
    X = np.asarray(a0.values, float) * f0
    Y = np.asarray(a1.values, float) * f1
    Z = np.asarray(result.columns[col], float).reshape(a1.n, a0.n) * _scale(D, col)
    total = Z.size
    bad = _unstable(result.columns, col, total).reshape(a1.n, a0.n)
    fig, ax = plt.subplots(figsize=(7.8, 5.4), layout="constrained")
    handles = []
    fin = Z[np.isfinite(Z)]
    Zm = np.ma.masked_invalid(Z)
    if fin.size:
        lo, hi = float(fin.min()), float(fin.max())
        if lo == hi:
            lo, hi = lo - max(abs(lo), 1e-12) * 0.01, hi + max(abs(hi), 1e-12) * 0.01
        levels = _map_levels(lo, hi)
        signed = "damping_ratio" in col or (lo < 0 < hi)
        if signed:
            span = max(abs(lo), abs(hi))
            norm = mcolors.TwoSlopeNorm(vcenter=0.0, vmin=min(levels[0], -1e-3 * span),
                                        vmax=max(levels[-1], 1e-3 * span))
            cmap = "RdBu"
        else:
            norm, cmap = mcolors.Normalize(levels[0], levels[-1]), "viridis"
        cf = ax.contourf(X, Y, Zm, levels=levels, cmap=cmap, norm=norm, extend="neither")
        cb = fig.colorbar(cf, ax=ax)
        cb.set_label(_label(D, col), **_PLAIN)
        step = math.ceil(len(levels) / 9)          # at most about 9 ticks, 0 among them
        i0 = int(np.argmin(np.abs(levels)))
        cb.set_ticks([v for i, v in enumerate(levels) if (i - i0) % step == 0])
        fine = _fine_levels(Z, levels)
        if fine.size:              # decades the filled levels lump together (near 0): labelled isolines
            cl = ax.contour(X, Y, Zm, levels=fine, colors="0.25", linewidths=0.6, linestyles="-")
            ax.clabel(cl, fmt=lambda v: f"{v:g}", fontsize=7, inline=True)
        if signed and lo < 0 < hi:
            cs = ax.contour(X, Y, Zm, levels=[0.0], colors="k", linewidths=1.8)
            ax.clabel(cs, fmt={0.0: "stability boundary"}, fontsize=8, inline=True, inline_spacing=4)
            cb.ax.axhline(0.0, color="k", lw=1.8)
            handles.append(Line2D([], [], color="k", lw=1.8,
                                  label=f"stability boundary ({_symbol(col) or _name(col)} = 0)"))
    else:
        ax.text(0.5, 0.5, "no finite values to map", transform=ax.transAxes, ha="center", **_PLAIN)
    if bad.any():
        ax.contourf(X, Y, bad.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
        handles.append(Patch(facecolor="none", edgecolor="0.2", hatch="///", label="unstable (net)"))
    d0, d1 = _design_x(design_point, a0.key), _design_x(design_point, a1.key)
    if d0 is not None and d1 is not None:
        label = f"design: {_text(D, a0.key, d0)}, {_text(D, a1.key, d1)}"
        if _inside(d0 * f0, X) and _inside(d1 * f1, Y):
            ax.plot([d0 * f0], [d1 * f1], marker="*", ms=17, mfc="gold", mec="k", mew=1.2, ls="none", zorder=6)
            ax.annotate("design", (d0 * f0, d1 * f1), xytext=(9, 7), textcoords="offset points", fontsize=9,
                        fontweight="bold", bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                                                 "alpha": 0.75}, **_PLAIN)
            handles.append(Line2D([], [], marker="*", ms=13, mfc="gold", mec="k", ls="none", label=label))
        else:
            handles.append(Line2D([], [], ls="none", label=f"{label} (outside the map)"))
    ax.set_xlabel(_label(D, a0.key), **_PLAIN)
    ax.set_ylabel(_label(D, a1.key), **_PLAIN)
    if getattr(a0, "log", False) and X.min() > 0:
        ax.set_xscale("log")
    if getattr(a1, "log", False) and Y.min() > 0:
        ax.set_yscale("log")
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13),
                  ncol=min(len(handles), 3), frameon=False)
    _set_title(ax, (f"{title}\n" if title else "") + _name(col), fontsize=10)
    return fig


def save(fig, path, commit: bool = True, option: str | None = None):
    """Save a figure atomically (format from the extension, see :func:`dualspin.output.save_figure`)
    and close it; returns the uncommitted :class:`dualspin.output.OutputFile` when ``commit`` is False."""
    from .output import save_figure

    try:
        return save_figure(fig, path, commit, option)
    finally:
        plt.close(fig)


# text drawn as given: no mathtext ($...$), no LaTeX, whatever the user's matplotlibrc says
_PLAIN = {"parse_math": False, "usetex": False}


def _wrap(text: str, width_in: float, fontsize: float) -> str:
    """``text`` broken into lines that fit ``width_in`` inches at ``fontsize`` points (existing line
    breaks kept): a long design name does not run off the figure."""
    import textwrap

    chars = max(int(width_in * 72 / (0.55 * fontsize)), 20)
    return "\n".join(textwrap.fill(line, chars) if len(line) > chars else line for line in text.split("\n"))


def _set_title(ax, title: str, **kw) -> None:
    """A title that may carry user text (a design's name): drawn literally, never parsed as mathtext,
    wrapped to the width of the axes."""
    fs = kw.get("fontsize", 10)
    width = ax.get_position().width * ax.figure.get_figwidth()
    ax.set_title(_wrap(title, width, fs if isinstance(fs, (int, float)) else 10), **kw, **_PLAIN)


def model_text(sim) -> str:
    """The model of a :class:`dualspin.simulate.SimResult` in words: ``linear model``, ``nonlinear model``,
    ``linear model, sampled-data controller``; ``single-axis body`` for a vehicle without nutation
    (one linear model)."""
    m = str(sim.model)
    sampled = "sampled-data" in m
    if not sim.has_nutation:
        return "single-axis body" + (", sampled-data controller" if sampled else "")
    base = m.split(" (", 1)[0]
    return f"{base} model" + (", sampled-data controller" if sampled else "")


def _sim_title(sim, title: str | None) -> str:
    """``title`` with the model worded by :func:`model_text` (``"<name>: <model> simulation"`` as the CLI
    writes it becomes ``"<name>: nonlinear model"``); the model appended when the title does not say it."""
    words = model_text(sim)
    if not title:
        return f"Time response ({words})"
    for tail in (f"{sim.model} simulation", f"{sim.model} model", str(sim.model)):
        if title.endswith(tail):
            return title[: len(title) - len(tail)] + words
    return title if words in title else f"{title} ({words})"


def _inertia(sim, vehicle):
    """The payload-frame inertia matrix J (kg m²) of the simulated vehicle, from ``vehicle`` (a
    :class:`~dualspin.vehicle.DualSpinVehicle`) or the nonlinear run's own parameters; None if neither."""
    if vehicle is not None and getattr(vehicle, "has_nutation", False):
        return np.asarray(vehicle.inertia_matrix(), float)
    P = getattr(sim, "params", None)
    J = getattr(P, "J", None)
    return None if J is None else np.asarray(J, float)


def cone_angle_deg(sim, J) -> np.ndarray:
    """Nutation cone half-angle (deg) of a simulation: :func:`dualspin.simulate.cone_angle_deg` (the one
    definition) of its rates and momentum with the inertia matrix ``J``."""
    from .simulate import cone_angle_deg as cone

    return cone(sim.omega, sim.momentum, J)


def _period(sim) -> float | None:
    """The longest period (s) of the modes' exact roots (the reference of the run): the window over
    which every signal's envelope is taken; None if unknown."""
    ref = getattr(sim, "reference", None)
    w = [abs(r.imag) for r in ref.roots.values() if abs(r.imag) > 0] if ref is not None else []
    return 2 * math.pi / min(w) if w else None


def envelope(t, x, period: float | None = None):
    """Upper and lower envelopes of ``x``: its largest and smallest value over each whole window of
    one ``period`` (the slowest oscillation in it, so beating is followed, not drawn; the record's
    1/200 when unknown), placed at the window's extreme; ``(t_up, up, t_lo, lo)``."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    n = t.size
    if n < 4:
        return t, x, t, x
    dt = (t[-1] - t[0]) / (n - 1)
    w = int(round(period / dt)) if period and dt > 0 else n // 200
    w = min(max(w, 2), n)
    m = (n // w) * w
    blocks = x[:m].reshape(-1, w)
    base = np.arange(0, m, w)
    iu, il = base + blocks.argmax(axis=1), base + blocks.argmin(axis=1)
    return t[iu], x[iu], t[il], x[il]


RAW = {"lw": 0.6, "alpha": 0.45}       # raw signals: thin, beneath the envelopes
ENV = {"lw": 1.7}


def _with_envelope(ax, t, x, color, label, period) -> None:
    ax.plot(t, x, color=color, **RAW)
    tu, up, tl, lo = envelope(t, x, period)
    ax.plot(tu, up, color=color, label=label, **ENV)
    ax.plot(tl, lo, color=color, **ENV)


def transient_figure(sim, title: str | None = None, analysis=None, *, display=None, vehicle=None):
    """Time histories of a :class:`dualspin.simulate.SimResult`, raw signals thin beneath their
    envelopes: the transverse rates with their magnitude |ω_T| and the fitted decay, the nutation cone
    half-angle (:func:`cone_angle_deg`; needs the inertias: ``vehicle``, ``analysis.vehicle`` or a
    nonlinear run's own), payload azimuth, motor torque, rotor rate, modal coordinates and damper.
    The title says the model (:func:`model_text`). ``display`` is accepted for a uniform signature
    (time histories are in SI)."""
    if vehicle is None and analysis is not None:
        vehicle = getattr(analysis, "vehicle", None)
    J = _inertia(sim, vehicle) if sim.has_nutation else None
    panels = []
    if sim.has_nutation:
        panels += ["rates"] + (["cone"] if J is not None else []) + ["azimuth", "torque", "rotor"]
    else:
        panels += ["azimuth", "torque"]
    if sim.modal.shape[1]:
        panels.append("modal")
    if sim.damper is not None:
        panels.append("damper")
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.75 * len(panels) + 0.9), sharex=True,
                             layout="constrained")
    axes = np.atleast_1d(axes)
    t = sim.t
    p_main = _period(sim)
    for ax, p in zip(axes, panels):
        if p == "rates":
            ax.plot(t, sim.omega[:, 0], color="C0", label=r"$\omega_x$", **RAW)
            ax.plot(t, sim.omega[:, 1], color="C1", label=r"$\omega_y$", **RAW)
            ax.plot(t, np.hypot(sim.omega[:, 0], sim.omega[:, 1]), color="k", label=r"$|\omega_T|$", **ENV)
            f = sim.nutation_fit
            if f is not None:
                a0 = f.amplitude if np.isfinite(f.amplitude) else np.max(np.abs(sim.omega[t >= f.t_start, 0][:50]))
                env = a0 * np.exp(-(t - f.t_start) * f.rate)
                m = (t >= f.t_start) & (t <= f.t_end)
                ax.plot(t[m], env[m], color="tab:red", ls="--", lw=1.1, zorder=4, label=f"fit: τ = {f.tau:.4g} s")
                ax.plot(t[m], -env[m], color="tab:red", ls="--", lw=1.1, zorder=4)
            ax.set_ylabel("transverse rate [rad/s]")
        elif p == "cone":
            ax.plot(t, cone_angle_deg(sim, J), color="C4", **ENV)
            ax.set_ylabel("cone half-angle [deg]")
            ax.set_ylim(bottom=0)
        elif p == "azimuth":
            _with_envelope(ax, t, np.degrees(sim.azimuth), "C2", None, p_main)
            ax.set_ylabel("payload azimuth [deg]")
        elif p == "torque":
            _with_envelope(ax, t, sim.torque, "C3", None, p_main)
            ax.set_ylabel("motor torque [N m]")
        elif p == "rotor":
            _with_envelope(ax, t, sim.rotor_rate * 60 / (2 * math.pi), "C5", None, p_main)
            ax.set_ylabel("rotor rate [rpm]")
            ax.ticklabel_format(axis="y", useOffset=False)
        elif p == "modal":
            for i in range(sim.modal.shape[1]):
                f = sim.flex_fits[i] if i < len(sim.flex_fits) else None
                lab = f"q{i}" + (f": fitted ζ = {100 * f.damping_ratio:.3f} %" if f else "")
                _with_envelope(ax, t, sim.modal[:, i], f"C{i % 10}", lab, p_main)
            ax.set_ylabel(r"modal q [$\sqrt{\mathrm{kg}}\,\mathrm{m}$]")
        elif p == "damper":
            _with_envelope(ax, t, sim.damper, "C8", None, p_main)
            ax.set_ylabel("damper u [m]")
        if p in ("rates", "modal"):
            lo, hi = ax.get_ylim()
            ax.set_ylim(lo, hi + 0.3 * (hi - lo))          # headroom: the legend above the signals
            ax.legend(fontsize=8, loc="upper right", ncol=4 if p == "rates" else 2)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    _set_title(axes[0], _sim_title(sim, title), fontsize=10)
    fig.align_ylabels(axes)
    return fig


def acquisition_figure(acq, title: str | None = None):
    """The despin acquisition (:class:`dualspin.scenario.AcquisitionResult`): payload spin rate omega_z,
    rotor rate, nutation cone half-angle, motor torque (applied; commanded dashed, clipped to the plot)
    and the pointing error after the hand-over, against time, the hand-over marked."""
    sim = acq.sim
    t = sim.t
    th = acq.despin_time_s
    panels = ["payload", "rotor", "cone", "torque"] + (["pointing"] if th is not None else [])
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.7 * len(panels) + 0.9), sharex=True,
                             layout="constrained")
    axes = np.atleast_1d(axes)
    lim = sim.torque_limit
    for ax, p in zip(axes, panels):
        if p == "payload":
            ax.plot(t, np.degrees(sim.omega[:, 2]), color="C0", lw=1.2, label=r"$\omega_z$")
            ax.axhline(math.degrees(acq.handover_rate), color="0.4", ls=":", lw=1.0,
                       label=f"hand-over rate {math.degrees(acq.handover_rate):.3g} deg/s")
            ax.set_ylabel("payload spin rate [deg/s]")
        elif p == "rotor":
            ax.plot(t, sim.rotor_rate * 60 / (2 * math.pi), color="C5", lw=1.2)
            ax.set_ylabel("rotor rate [rpm]")
            ax.ticklabel_format(axis="y", useOffset=False)
        elif p == "cone":
            ax.plot(t, sim.cone_angle_deg, color="C4", lw=1.0)
            ax.set_ylabel("cone half-angle [deg]")
            ax.set_ylim(bottom=0)
        elif p == "torque":
            ax.plot(t, sim.commanded_torque, color="0.55", ls="--", lw=0.8, label="commanded")
            ax.plot(t, sim.torque, color="C3", lw=1.0, label="applied")
            if math.isfinite(lim):
                for sgn in (1, -1):
                    ax.axhline(sgn * lim, color="k", ls=":", lw=0.8)
                ax.set_ylim(-1.6 * lim, 1.6 * lim)
            ax.set_ylabel("motor torque [N m]")
        elif p == "pointing":
            j = acq.handover_index
            ax.plot(t[j:], acq.pointing_error_deg, color="C2", lw=1.0)
            ax.set_ylabel("pointing error [deg]")
        if th is not None:
            ax.axvline(th, color="tab:green", ls="--", lw=1.0, label=f"hand-over t = {th:.4g} s"
                       if p == "payload" else None)
        if p in ("payload", "torque"):
            ax.legend(fontsize=8, loc="upper right")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    words = "despin acquisition (nonlinear model)"
    _set_title(axes[0], (f"{title} (nonlinear model)" if "acquisition" in title.lower() else f"{title}: {words}")
               if title else words.capitalize(), fontsize=10)
    fig.align_ylabels(axes)
    return fig


# --- the paper's figures ------------------------------------------------------------------------

def fig3_m_function(curves, operating_points=(), title="Fig. 3: active nutation damping vs loop gain and phase"):
    """Fig. 3: M(A-bar, phi) (signed; tau is proportional to -M) against A-bar for several phases
    (``curves``: phase_deg -> (A_bar, M)); the stable region M < 0 (phi in the third or fourth
    quadrant) shaded; design operating points (``operating_points``: (label, A_bar, phase_deg, M))."""
    fig, ax = plt.subplots(figsize=(7.5, 5.2), layout="constrained")
    for phase, (a, m) in curves.items():
        stable = 180 < phase % 360 < 360
        ax.plot(a, m, ls="-" if stable else ":", label=f"φ = {phase:g}° ({'damps' if stable else 'drives'})")
    for label, a, phase, m in operating_points:
        ax.plot([a], [m], "o", ms=9, mfc="none", mew=2, label=f"{label}: Ā = {a:.3g}, φ = {phase:.0f}°")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=0.1)
    lo, hi = ax.get_ylim()
    ax.axhspan(min(lo, -1e3), 0, color="tab:green", alpha=0.08)
    ax.set_ylim(lo, hi)
    ax.text(0.5, 0.025, "stable region: M < 0, 180° < φ < 360° (τ > 0)", transform=ax.transAxes,
            ha="center", fontsize=8, color="darkgreen", **_PLAIN)
    ax.text(0.5, 0.085, r"$\tau = -2\,(1-r)^{1/2}\,M\,/\,(r\,\omega_n)$", transform=ax.transAxes,
            ha="center", fontsize=9, color="darkgreen")
    ax.axvline(1.0, color="0.6", lw=0.7)
    ax.axhline(0.0, color="0.3", lw=0.7)
    ax.set_xlabel(r"loop gain at the mode $\bar{A} = A/(1-r)$ [-]")
    ax.set_ylabel(r"interaction function $M(\bar{A}, \phi)$, signed [-]")
    _set_title(ax, title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12))
    return fig


def fig6_tau_vs_spin(result, title="Fig. 6: closed-loop nutation time constant vs spin speed and Ixz^P", *,
                     display=None, design_point=None):
    """Fig. 6 from a sweep over spin rate (first key) and Ixz^P (second): exact (solid) and
    corrected closed form (dashed), in the paper's units (``display``, default imperial: rpm, slug ft²)."""
    D = display if display is not None else Display(system="imperial")
    fig = sweep_figure(result, "nutation.tau_exact_s", title=title, display=D, design_point=design_point,
                       kind="curves")
    ax = fig.axes[0]
    ax0, ax1 = result.axes[0], result.axes[1]
    fx = _scale(D, ax0.key)
    x = np.asarray(ax0.values, float) * fx
    cf = np.asarray(result.columns["nutation.tau_closed_form_s"]).reshape(-1, ax0.n)[: ax1.n]
    for j, row in enumerate(cf):
        ax.plot(x, row, ls="--", lw=0.8, color=f"C{j}")
    leg = ax.get_legend()
    hs = list(leg.legend_handles) if leg else []
    labels = [t.get_text() for t in leg.get_texts()] if leg else []
    hs += [Line2D([], [], color="k", lw=1.4), Line2D([], [], color="k", ls="--", lw=0.8)]
    labels += ["exact root", "closed form (corrected)"]
    ax.legend(hs, labels, fontsize=8, title=_name(ax1.key), title_fontsize=8)
    ax.set_ylabel(r"nutation time constant $\tau_{dcs}$ [s]", parse_math=True)
    return fig


def fig9_damping_vs_frequency(results: dict, title="Fig. 9: closed-loop flexible-mode damping vs mode frequency",
                              paper_boundary=32.0):
    """Fig. 9: modal damping (exact root, closed form dashed) against mode frequency for each
    sweep in ``results`` (label -> SweepResult), stability boundaries marked."""
    fig, ax = plt.subplots(figsize=(7.5, 4.8), layout="constrained")
    for j, (label, r) in enumerate(results.items()):
        x = r.axes[0].values
        ax.plot(x, 100 * r.columns["flex_modes.0.damping_ratio_exact"], color=f"C{j}", label=f"{label} (exact)")
        ax.plot(x, 100 * r.columns["flex_modes.0.damping_ratio_closed_form"], color=f"C{j}", ls="--", lw=0.8,
                label=f"{label} (closed form)")
        for b in r.boundaries:
            if b["result"] == "flex_modes.0.damping_ratio_exact":
                ax.axvline(b["crossing"], color=f"C{j}", ls=":", lw=1)
                ax.annotate(f" {b['crossing']:.1f} Hz", (b["crossing"], 0.9), xycoords=("data", "axes fraction"),
                            color=f"C{j}", fontsize=8)
    if paper_boundary:
        ax.axvline(paper_boundary, color="k", lw=0.8, alpha=0.5)
        ax.annotate(f" paper: {paper_boundary:g} Hz", (paper_boundary, 0.8), xycoords=("data", "axes fraction"),
                    fontsize=8)
    ax.axhline(0, color="0.5", lw=0.6)
    _finish(ax, "mode frequency [Hz]", "closed-loop modal damping ratio [%]", title)
    return fig


def fig7_nutation_transient(sim, tau_exact=None, title="Fig. 7: nutation transient response"):
    """Fig. 7: the transverse rates of the nutation transient (thin) beneath their magnitude |ω_T|
    (bold), with the fitted exponential envelope."""
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    ax.plot(sim.t, sim.omega[:, 0], color="C0", label=r"$\omega_x$", **RAW)
    ax.plot(sim.t, sim.omega[:, 1], color="C1", label=r"$\omega_y$", **RAW)
    ax.plot(sim.t, np.hypot(sim.omega[:, 0], sim.omega[:, 1]), color="k", label=r"$|\omega_T|$", **ENV)
    f = sim.nutation_fit
    if f is not None:
        a0 = np.max(np.abs(sim.omega[:, 0]))
        ax.plot(sim.t, a0 * np.exp(-sim.t / f.tau), color="tab:red", ls="--", lw=1.1,
                label=f"fitted envelope, τ = {f.tau:.4g} s")
        ax.plot(sim.t, -a0 * np.exp(-sim.t / f.tau), color="tab:red", ls="--", lw=1.1)
    if tau_exact:
        ax.plot([], [], " ", label=f"exact root: τ = {tau_exact:.4g} s")
    _finish(ax, "time [s]", "transverse rate [rad/s]", title)
    return fig


def fig10_flex_transient(sims: dict, title="Fig. 10: flexible-mode transient response (ζ_s = 0.5 %)"):
    """Fig. 10: modal coordinate transients (label -> SimResult), each with its fitted damping."""
    fig, axes = plt.subplots(len(sims), 1, figsize=(7.5, 2.4 * len(sims) + 0.6), sharex=True, layout="constrained")
    for ax, (label, s) in zip(np.atleast_1d(axes), sims.items()):
        f = s.flex_fits[0]
        _with_envelope(ax, s.t, s.modal[:, 0], "C0", label + (f": damping {100 * f.damping_ratio:.3f} %" if f else ""),
                       _period(s))
        ax.set_ylabel(r"q [$\sqrt{\mathrm{kg}}\,\mathrm{m}$]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    np.atleast_1d(axes)[0].set_title(title, fontsize=10)
    return fig


def paper_figures(rep, *, display=None) -> dict:
    """Every paper figure of a :class:`dualspin.paper.Reproduction`: name -> matplotlib figure
    (Fig. 6 in ``display``'s units, default the paper's: rpm, slug ft²)."""
    f = rep.figures
    out = {}
    if "fig3" in f:
        out["fig3"] = fig3_m_function(f["fig3"]["curves"], f["fig3"]["points"])
    if "fig6" in f:
        out["fig6"] = fig6_tau_vs_spin(f["fig6"], display=display)
    if "fig7" in f:
        out["fig7"] = fig7_nutation_transient(f["fig7"], rep.rows[0].exact)
    if "fig9_paper_pointing" in f:
        out["fig9"] = fig9_damping_vs_frequency({"with notch": f["fig9_paper_pointing"],
                                                 "without notch": f["fig9_paper_pointing_no_notch"]})
    if "fig10_coupled" in f:
        out["fig10"] = fig10_flex_transient({"uncoupled, δ_f² = 0": f["fig10_uncoupled"],
                                             "coupled, δ_f² = 4.55 slug ft²": f["fig10_coupled"]})
    return out


# --- loop plots --------------------------------------------------------------------------------

def _finish(ax, xlabel: str, ylabel: str, title: str | None, legend_size: float = 8) -> None:
    """Axis labels (with units), title, grid and legend: what every figure carries."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=legend_size)


def _mode_label(name: str) -> str:
    return "nutation" if name == "nutation" else name.replace("flex_modes.", "mode ")


def bode_figure(resp, title="Despin loop H(jw) = G/(Izz s^2): Bode"):
    """Bode plot of H (solid) and the full loop L with its dipoles (thin), phase in [0, 360) with
    the damping band 180-360 deg shaded, the modes' frequencies and the margins marked."""
    fig, (am, ap) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, layout="constrained")
    w = resp.w
    am.semilogx(w, 20 * np.log10(np.abs(resp.H)), label="H (composite loop)")
    if resp.L is not None:
        am.semilogx(w, 20 * np.log10(np.abs(resp.L)), lw=0.6, alpha=0.7, label="L (with dipoles)")
    ap.semilogx(w, np.mod(np.degrees(np.angle(resp.H)), 360), ".", ms=1.2, label="phase of H")
    ap.axhspan(180, 360, color="tab:green", alpha=0.08, label="damping band 180-360 deg")
    for k, (name, wm, Hm) in enumerate(resp.marks):
        ph = math.degrees(np.angle(Hm)) % 360
        for ax in (am, ap):
            ax.axvline(wm, color=f"C{k + 2}", ls="--", lw=0.8)
        am.annotate(f" {_mode_label(name)}\n {wm:.3g} rad/s", (wm, 0.05), xycoords=("data", "axes fraction"),
                    fontsize=7, color=f"C{k + 2}")
        ap.plot([wm], [ph], "o", color=f"C{k + 2}", label=f"{_mode_label(name)}: phi = {ph:.0f} deg")
    m = resp.margins
    if math.isfinite(m.crossover_rad_s):
        am.axvline(m.crossover_rad_s, color="k", lw=0.6)
        am.annotate(f" crossover {m.crossover_rad_s:.3g} rad/s\n PM {m.phase_margin_deg:.1f} deg, "
                    f"GM {m.gain_margin_db:.1f} dB", (m.crossover_rad_s, 0.8), xycoords=("data", "axes fraction"),
                    fontsize=7)
    am.axhline(0, color="0.5", lw=0.6)
    am.set_ylabel("magnitude [dB]")
    ap.set_ylabel("phase [deg], mod 360")
    ap.set_ylim(0, 360)
    ap.set_yticks([0, 90, 180, 270, 360])
    ap.set_xlabel("frequency [rad/s]")
    for ax in (am, ap):
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, loc="upper right")
    am.set_title(title, fontsize=10)
    return fig


def nichols_figure(resp, title="Despin loop H(jw): Nichols"):
    """Nichols chart of H: phase (0-360 deg) against gain (dB), modes marked, damping band shaded."""
    fig, ax = plt.subplots(figsize=(7, 5), layout="constrained")
    ph = np.mod(np.degrees(np.angle(resp.H)), 360)
    ax.plot(ph, 20 * np.log10(np.abs(resp.H)), ".", ms=1.2, label="H(jw)")
    ax.axvspan(180, 360, color="tab:green", alpha=0.08, label="damping band 180-360 deg")
    for k, (name, wm, Hm) in enumerate(resp.marks):
        ax.plot([math.degrees(np.angle(Hm)) % 360], [20 * math.log10(abs(Hm))], "o", ms=8, color=f"C{k + 2}",
                label=f"{_mode_label(name)} ({wm:.3g} rad/s)")
    ax.plot([180], [0], "kx", ms=10, label="critical point (180 deg, 0 dB)")
    ax.set_xlim(0, 360)
    ax.set_xticks([0, 90, 180, 270, 360])
    _finish(ax, "phase of H [deg], mod 360", "gain of H [dB]", title, legend_size=7)
    return fig


def locus_figure(locus, title=None, *, display=None):
    """Closed-loop roots of each mode in the s-plane as the parameter moves, nominal marked (its value
    in ``display``'s units, default SI)."""
    D = _display(display)
    modes = list(locus.roots)
    fig, axes = plt.subplots(1, len(modes), figsize=(4.2 * len(modes) + 1.2, 4.2), layout="constrained",
                             squeeze=False)
    relative = bool(locus.nominal) and np.all(np.asarray(locus.values) / locus.nominal > 0)
    if relative:                # the values as multiples of the nominal, on a log colour scale
        ratio = np.asarray(locus.values, float) / locus.nominal
        norm = mcolors.LogNorm(ratio.min(), ratio.max())
    else:                       # a nominal of 0: the values themselves
        ratio = np.asarray(locus.values, float) * _scale(D, locus.key)
        norm = mcolors.Normalize(ratio.min(), ratio.max())
    for ax, name in zip(axes[0], modes):
        r = locus.roots[name]
        sc = ax.scatter(r.real, r.imag, c=ratio, norm=norm, cmap="viridis", s=9)
        i = int(np.argmin(np.abs(locus.values - locus.nominal)))
        ax.plot(r.real[i], r.imag[i], "r*", ms=12, label="nominal")
        ax.axvline(0, color="k", lw=0.8)
        ax.axvspan(0, max(r.real.max(), 0) * 1.1 + 1e-12, color="tab:red", alpha=0.07)
        ax.set_xlabel("Re s [1/s]")
        ax.set_ylabel("Im s [rad/s]")
        ax.set_title(_mode_label(name), fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    cb = fig.colorbar(sc, ax=axes[0].tolist())
    cb.set_label(f"{_name(locus.key)} / nominal" if relative else _label(D, locus.key), **_PLAIN)
    fig.suptitle(title or f"Root locus of the closed-loop mode roots against the {_name(locus.key)}\n"
                 f"(nominal {_text(D, locus.key, locus.nominal)})", fontsize=10,
                 **_PLAIN)
    return fig
