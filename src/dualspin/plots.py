"""All matplotlib: functions take result objects and return figures; no computation inside."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .vehicle import SLUG_FT2  # noqa: E402

# display conversions: kind -> (factor from SI, unit label)
_DISPLAY = {
    "angular_rate": (60 / (2 * math.pi), "rpm"),
    "frequency": (1.0, "Hz"),
    "inertia": (1 / SLUG_FT2, "slug ft$^2$"),
    "time": (1.0, "s"),
    "delay": (1.0, "s"),
    "gain": (math.pi / 180 / 1.3558179483314004, "ft lbf/deg"),
    "dimensionless": (1.0, ""),
}


def _axis_label(ax_obj) -> tuple[float, str]:
    f, u = _DISPLAY.get(ax_obj.kind, (1.0, "SI"))
    if ax_obj.kind == "angular_rate" and not ax_obj.key.endswith("spin_rate"):
        f, u = 1.0, "rad/s"
    return f, f"{ax_obj.key} [{u}]" if u else ax_obj.key


def _y_label(col: str) -> tuple[float, str]:
    if "damping_ratio" in col:
        return 100.0, f"{col} [%]"
    if col.endswith("_s"):
        return 1.0, f"{col} [s]"
    if col.endswith("_deg"):
        return 1.0, f"{col} [deg]"
    return 1.0, col


def default_y(result) -> str:
    """The result a sweep plot shows by default: nutation tau, else the first mode's damping."""
    which = "exact" if result.exact else "closed_form"
    if f"nutation.tau_{which}_s" in result.columns:
        return f"nutation.tau_{which}_s"
    return f"flex_modes.0.damping_ratio_{which}"


def _twin(y: str) -> str:
    """The damping-ratio column whose zero crossing is a boundary of ``y``."""
    if ".tau_" in y and y.endswith("_s"):
        return y.replace(".tau_", ".damping_ratio_")[:-2]
    return y


def sweep_figure(result, y: str | None = None, title: str | None = None, extra=()):
    """y against the first key, one curve per value of the second key (further keys at their
    first value); stability boundaries of the first curve marked; ``extra`` columns dashed beside y
    (one-key sweeps)."""
    y = y or default_y(result)
    if y not in result.columns:
        raise KeyError(y)
    ax0 = result.axes[0]
    fx, xlabel = _axis_label(ax0)
    fy, ylabel = _y_label(y)
    data = np.asarray(result.columns[y], float).reshape(-1, ax0.n)   # one row per other-key combination
    fig, ax = plt.subplots(figsize=(7.5, 4.8), layout="constrained")
    if len(result.axes) > 1:
        ax1 = result.axes[1]
        f1, _ = _axis_label(ax1)
        unit = _DISPLAY.get(ax1.kind, (1, ""))[1]
        for j, row in enumerate(data[: ax1.n]):
            ax.plot(ax0.values * fx, row * fy, label=f"{ax1.key.split('.')[-1]} = {ax1.values[j] * f1:.4g} {unit}")
        ax.legend(fontsize=8, ncol=2 if ax1.n > 6 else 1)
    else:
        ax.plot(ax0.values * fx, data[0] * fy, color="C0", label=y)
        for k, col in enumerate(extra):
            ax.plot(ax0.values * fx, np.asarray(result.columns[col], float) * fy, color=f"C{k + 1}", ls="--",
                    label=col)
        if extra:
            ax.legend(fontsize=8)
    first = {a.key: float(a.values[0]) for a in result.axes[1:]}
    for b in result.boundaries:
        if b["result"] == _twin(y) and b["at"] == first:
            ax.axvline(b["crossing"] * fx, color="k", ls="--", lw=0.8)
            ax.annotate(f" boundary {b['crossing'] * fx:.4g}", (b["crossing"] * fx, 0.02),
                        xycoords=("data", "axes fraction"), fontsize=8)
    if "damping_ratio" in y:
        ax.axhline(0.0, color="0.5", lw=0.6)
    fin = data[np.isfinite(data)]
    if fin.size and fin.min() > 0 and fin.max() > 100 * fin.min():
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if title:
        _set_title(ax, title, fontsize=10)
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


def _set_title(ax, title: str, **kw) -> None:
    """A title that may carry user text (a design's name): drawn literally, never parsed as mathtext."""
    ax.set_title(title, **kw, **_PLAIN)


def transient_figure(sim, title: str | None = None, analysis=None):
    """Time histories of a :class:`dualspin.simulate.SimResult`: transverse rates with the
    fitted envelope, payload azimuth, motor torque, rotor rate and modal coordinates."""
    panels = []
    if sim.has_nutation:
        panels += ["rates", "azimuth", "torque", "rotor"]
    else:
        panels += ["azimuth", "torque"]
    if sim.modal.shape[1]:
        panels.append("modal")
    if sim.damper is not None:
        panels.append("damper")
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.9 * len(panels) + 0.8), sharex=True,
                             layout="constrained")
    axes = np.atleast_1d(axes)
    t = sim.t
    for ax, p in zip(axes, panels):
        if p == "rates":
            ax.plot(t, sim.omega[:, 0], lw=0.6, label=r"$\omega_x$")
            ax.plot(t, sim.omega[:, 1], lw=0.6, label=r"$\omega_y$", alpha=0.7)
            f = sim.nutation_fit
            if f is not None:
                a0 = f.amplitude if np.isfinite(f.amplitude) else np.max(np.abs(sim.omega[t >= f.t_start, 0][:50]))
                env = a0 * np.exp(-(t - f.t_start) * f.rate)
                m = (t >= f.t_start) & (t <= f.t_end)
                ax.plot(t[m], env[m], "k--", lw=0.9, label=f"fit: tau = {f.tau:.4g} s")
                ax.plot(t[m], -env[m], "k--", lw=0.9)
            ax.set_ylabel("rate [rad/s]")
        elif p == "azimuth":
            ax.plot(t, np.degrees(sim.azimuth), lw=0.7, color="C2")
            ax.set_ylabel("azimuth [deg]")
        elif p == "torque":
            ax.plot(t, sim.torque, lw=0.7, color="C3")
            ax.set_ylabel("motor torque [N m]")
        elif p == "rotor":
            ax.plot(t, sim.rotor_rate * 60 / (2 * math.pi), lw=0.7, color="C4")
            ax.set_ylabel("rotor [rpm]")
            ax.ticklabel_format(axis="y", useOffset=False)
        elif p == "modal":
            for i in range(sim.modal.shape[1]):
                f = sim.flex_fits[i] if i < len(sim.flex_fits) else None
                lab = f"q{i}" + (f": zeta = {100 * f.damping_ratio:.3f} %" if f else "")
                ax.plot(t, sim.modal[:, i], lw=0.6, label=lab)
            ax.set_ylabel(r"modal q [$\sqrt{kg\,m^2}$]")
        elif p == "damper":
            ax.plot(t, sim.damper, lw=0.7, color="C5")
            ax.set_ylabel("damper u [m]")
        if p in ("rates", "modal"):
            ax.legend(fontsize=8, loc="upper right")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    if title:
        _set_title(axes[0], title, fontsize=10)
    return fig


# --- the paper's figures ------------------------------------------------------------------------

def fig3_m_function(curves, operating_points=(), title="Fig. 3: active nutation damping vs loop gain and phase"):
    """Fig. 3: M(A-bar, phi) (signed; tau is proportional to -M) against A-bar for several phases
    (``curves``: phase_deg -> (A_bar, M)); the stable region M < 0 (phi in the third or fourth
    quadrant) shaded; design operating points (``operating_points``: (label, A_bar, phase_deg, M))."""
    fig, ax = plt.subplots(figsize=(7.5, 5.2), layout="constrained")
    for phase, (a, m) in curves.items():
        stable = 180 < phase % 360 < 360
        ax.plot(a, m, ls="-" if stable else ":", label=f"phi = {phase:g} deg ({'damps' if stable else 'drives'})")
    for label, a, phase, m in operating_points:
        ax.plot([a], [m], "o", ms=9, mfc="none", mew=2, label=f"{label}: A = {a:.3g}, phi = {phase:.0f} deg")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=0.1)
    lo, hi = ax.get_ylim()
    ax.axhspan(min(lo, -1e3), 0, color="tab:green", alpha=0.08)
    ax.set_ylim(lo, hi)
    ax.text(0.99, 0.03, "stable region: M < 0, 180 deg < phi < 360 deg (tau > 0)", transform=ax.transAxes,
            ha="right", fontsize=8, color="darkgreen")
    ax.axvline(1.0, color="0.6", lw=0.7)
    ax.axhline(0.0, color="0.3", lw=0.7)
    ax.set_xlabel(r"loop gain at the mode $\bar{A} = A/(1-r)$ [-]")
    ax.set_ylabel(r"$M(\bar{A}, \phi)$ [-]  ($\tau = -2\sqrt{1-r}\,M/(r\,\omega_n)$)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12))
    return fig


def fig6_tau_vs_spin(result, title="Fig. 6: closed-loop nutation time constant vs spin speed and Ixz^P"):
    """Fig. 6 from a sweep over spin rate (first key) and Ixz^P (second): exact (solid) and
    corrected closed form (dashed)."""
    fig = sweep_figure(result, "nutation.tau_exact_s", title=title)
    ax = fig.axes[0]
    ax0, ax1 = result.axes[0], result.axes[1]
    fx, _ = _axis_label(ax0)
    cf = np.asarray(result.columns["nutation.tau_closed_form_s"]).reshape(-1, ax0.n)[: ax1.n]
    for j, row in enumerate(cf):
        ax.plot(ax0.values * fx, row, ls="--", lw=0.8, color=f"C{j}")
    ax.plot([], [], "k--", lw=0.8, label="closed form (corrected)")
    ax.legend(fontsize=8)
    ax.set_ylabel(r"$\tau_{dcs}$ [s] (solid: exact root)")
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
    """Fig. 7: the transverse rate of the nutation transient with its fitted envelope."""
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    ax.plot(sim.t, sim.omega[:, 0], lw=0.5, label=r"$\omega_x$")
    f = sim.nutation_fit
    if f is not None:
        a0 = np.max(np.abs(sim.omega[:, 0]))
        ax.plot(sim.t, a0 * np.exp(-sim.t / f.tau), "k--", lw=1, label=f"fitted envelope, tau = {f.tau:.4g} s")
        ax.plot(sim.t, -a0 * np.exp(-sim.t / f.tau), "k--", lw=1)
    if tau_exact:
        ax.plot([], [], " ", label=f"exact root: tau = {tau_exact:.4g} s")
    _finish(ax, "time [s]", "transverse rate [rad/s]", title)
    return fig


def fig10_flex_transient(sims: dict, title="Fig. 10: flexible-mode transient response (zeta_s = 0.5 %)"):
    """Fig. 10: modal coordinate transients (label -> SimResult), each with its fitted damping."""
    fig, axes = plt.subplots(len(sims), 1, figsize=(7.5, 2.4 * len(sims) + 0.6), sharex=True, layout="constrained")
    for ax, (label, s) in zip(np.atleast_1d(axes), sims.items()):
        f = s.flex_fits[0]
        ax.plot(s.t, s.modal[:, 0], lw=0.6, label=label + (f": damping {100 * f.damping_ratio:.3f} %" if f else ""))
        ax.set_ylabel(r"q [$\sqrt{kg\,m^2}$]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    np.atleast_1d(axes)[0].set_title(title, fontsize=10)
    return fig


def paper_figures(rep) -> dict:
    """Every paper figure of a :class:`dualspin.paper.Reproduction`: name -> matplotlib figure."""
    f = rep.figures
    out = {}
    if "fig3" in f:
        out["fig3"] = fig3_m_function(f["fig3"]["curves"], f["fig3"]["points"])
    if "fig6" in f:
        out["fig6"] = fig6_tau_vs_spin(f["fig6"])
    if "fig7" in f:
        out["fig7"] = fig7_nutation_transient(f["fig7"], rep.rows[0].exact)
    if "fig9_paper_pointing" in f:
        out["fig9"] = fig9_damping_vs_frequency({"with notch": f["fig9_paper_pointing"],
                                                 "without notch": f["fig9_paper_pointing_no_notch"]})
    if "fig10_coupled" in f:
        out["fig10"] = fig10_flex_transient({"uncoupled, delta_f^2 = 0": f["fig10_uncoupled"],
                                             "coupled, delta_f^2 = 4.55 slug ft^2": f["fig10_coupled"]})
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


def locus_figure(locus, title=None):
    """Closed-loop roots of each mode in the s-plane as the parameter moves, nominal marked."""
    modes = list(locus.roots)
    fig, axes = plt.subplots(1, len(modes), figsize=(4.2 * len(modes) + 1.2, 4.2), layout="constrained",
                             squeeze=False)
    f, unit = _DISPLAY.get(locus.kind, (1.0, ""))
    for ax, name in zip(axes[0], modes):
        r = locus.roots[name]
        sc = ax.scatter(r.real, r.imag, c=np.log10(locus.values / locus.nominal), cmap="viridis", s=9)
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
    cb.set_label(f"log10({locus.key.split('.')[-1]} / nominal)")
    fig.suptitle(title or f"Root locus of the closed-loop mode roots against {locus.key}", fontsize=10)
    return fig
