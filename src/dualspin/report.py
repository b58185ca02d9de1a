"""``dualspin report``: one self-contained HTML page assembled from a :class:`~dualspin.review.Review`.

No computation here: the review holds every number; this module formats tables,
draws the figures through :mod:`dualspin.plots` and inlines them as base64 PNG,
so the page opens offline with no network access.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math

from . import __version__, plots
from .analysis import MODELS
from .textout import loop_rows, verdict_summary
from .params import design_parameters, parameter_kind

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;max-width:1180px;margin:24px auto;
padding:0 20px;color:#1b1f24;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em} h2{border-bottom:2px solid #dde3ea;padding-bottom:.2em;margin-top:1.6em}
.meta{color:#57606a;font-size:.9em}
.verdicts{display:grid;grid-template-columns:repeat(auto-fit,minmax(340px,1fr));gap:12px}
.card{border-radius:8px;padding:12px 16px;border:1px solid #d0d7de}
.card.ok{background:#effaf1;border-color:#7cc08a} .card.bad{background:#fdf0ef;border-color:#e08b84}
.card h3{margin:.1em 0 .4em;font-size:1.05em} .card ul{margin:.2em 0;padding-left:1.2em;font-size:.93em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em} th,td{border:1px solid #d0d7de;padding:4px 9px;text-align:right}
th{background:#f3f5f8} td.l,th.l{text-align:left}
figure{margin:1em 0;text-align:center} figure img{max-width:100%;height:auto;border:1px solid #e4e8ee}
figcaption{font-size:.9em;color:#444;margin-top:.3em}
pre{background:#f6f8fa;padding:10px;border-radius:6px;overflow-x:auto;font-size:.85em}
"""


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plots.plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _num(x, fmt="{:.5g}", unit="") -> str:
    if x is None:
        return "&ndash;"
    if isinstance(x, bool):
        return "yes" if x else "<b>no</b>"
    if isinstance(x, float) and math.isinf(x):
        return "&infin;" if x > 0 else "&minus;&infin;"
    if isinstance(x, float) and math.isnan(x):
        return "&ndash;"
    return html.escape(fmt.format(x) + (f" {unit}" if unit else ""))


def _table(header, rows, left_cols=1) -> str:
    h = "".join(f'<th class="{"l" if i < left_cols else ""}">{html.escape(c)}</th>' for i, c in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i < left_cols else ""}">{c}</td>' for i, c in enumerate(r))
                   + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


def _figure(fig, caption: str, alt: str) -> str:
    return (f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{_png(fig)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _results_rows(ad: dict) -> list:
    rows = []
    sections = ([("Nutation", ad["nutation"], "r")] if ad["nutation"] else []) + \
        [(f"Mode {i} ({f['frequency_hz']:.5g} Hz)", f, "rho") for i, f in enumerate(ad["flex_modes"])]
    for name, d, ck in sections:
        rows.append([html.escape(name), _num(d[ck], "{:.4g}"), _num(d["gain"], "{:.4g}"),
                     _num(d["phase_deg"], "{:.1f}", "deg"),
                     _num(d["tau_published_s"], unit="s"), _num(d["tau_closed_form_s"], unit="s"),
                     _num(d["tau_exact_s"], unit="s"), _num(d["tau_net_exact_s"], unit="s"),
                     _num(100 * d["damping_ratio_published"], "{:.4f}", "%"),
                     _num(100 * d["damping_ratio_closed_form"], "{:.4f}", "%"),
                     _num(100 * d["damping_ratio_exact"], "{:.4f}", "%"),
                     _num(100 * d["damping_ratio_net_exact"], "{:.4f}", "%"),
                     html.escape(d["verdict"]["loop_effect"]), _num(d["stable"])])
    return rows


def _vehicle_rows(design, D) -> list:
    """Mass properties, spin and modes in their display units (``D``), beside the derived quantities."""
    v = design.vehicle
    t = lambda k, x: html.escape(D.text(k, x))  # noqa: E731
    rows = [[D.label("vehicle.Izz_payload", unit=False), t("vehicle.Izz_payload", v.Izz_payload), ""]]
    if v.has_nutation:
        for k in ("Ixx", "Iyy", "Izz_rotor", "Ixz_payload", "spin_rate"):
            rows.append([D.label("vehicle." + k, unit=False), t("vehicle." + k, getattr(v, k)), ""])
        rows.append(["nutation frequency ω_n (Eq. 5)", "", _num(v.omega_n, unit="rad/s")])
        rows.append(["nutation coupling r", "", _num(v.r, "{:.5g}")])
        rows.append(["Gyrostat (Izz_rotor < I_T)", "", _num(v.is_gyrostat)])
    for i, (m, rho) in enumerate(zip(v.flex_modes, v.rhos)):
        p = f"flex_modes.{i}."
        rows.append([f"mode {i}", t(p + "frequency", m.frequency),
                     f"δ² {t(p + 'effective_inertia', m.effective_inertia)}, ρ {_num(rho, '{:.4g}')}, "
                     f"ζ_s {_num(m.zeta, '{:.4g}')}"])
    if v.passive:
        for k in ("time_constant", "payload_time_constant", "rotor_time_constant"):
            if getattr(v.passive, k) is not None:
                rows.append([D.label("passive." + k, unit=False), t("passive." + k, getattr(v.passive, k)), ""])
    for i, dm in enumerate(v.dampers):
        p = "damper." if (len(v.dampers) == 1 and "damper" in design.raw) else f"dampers.{i}."
        rows.append([f"damper {i} ({dm.body})", t(p + "mass", dm.mass),
                     f"at ({', '.join(t(p + 'position', x) for x in dm.position)}) along "
                     f"{tuple(round(x, 4) for x in dm.axis)}, "
                     f"k {t(p + 'stiffness', dm.stiffness)}, c {t(p + 'damping', dm.damping)}"])
    return [[html.escape(r[0])] + r[1:] for r in rows]


def _inputs(design, D) -> str:
    rows = []
    for k, val in design_parameters(design).items():
        try:
            name, shown = D.label(k, unit=False), D.text(k, val, "{:.8g}")
        except KeyError:  # a key the registry does not name (display only)
            name, shown = k, f"{val:.8g}"
        rows.append([html.escape(k), html.escape(name), html.escape(_as_given(design.raw, k)), html.escape(shown)])
    return _table(["key", "quantity", "as given", "as displayed"], rows, left_cols=2)


def _as_given(raw: dict, key: str) -> str:
    from .config import get_path
    try:
        return str(get_path(raw, key))
    except Exception:  # noqa: BLE001 - display only
        return ""


def _key_name(key: str) -> str:
    """The registry's name of a key for a caption (the key itself if it has none)."""
    from .display import entry
    try:
        return entry(key).label
    except KeyError:
        return key


def _unstable_note(sw, mode: str) -> str:
    """``"; unstable stretches shaded"`` when a report sweep has unstable points of ``mode``, else ``""``."""
    import numpy as np
    s = sw.columns.get(f"{mode}.stable")
    return "; unstable stretches shaded red" if s is not None and not np.all(np.asarray(s, bool)) else ""


def _sim_caption(sim) -> str:
    """The time response's caption: only what the run measured (no empty items)."""
    sd = sim.to_dict()
    items = []
    if sd["tau_fit_s"] is not None and math.isfinite(sd["tau_fit_s"]):
        items.append(f"fitted nutation τ {sd['tau_fit_s']:.5g} s")
    fits = [(i, z) for i, z in enumerate(sd["flex_damping_fit"]) if z is not None and math.isfinite(z)]
    if fits:
        items.append(", ".join(f"mode {i} fitted damping ratio {100 * z:.4f} %" for i, z in fits))
    if sim.momentum.size:
        items.append(f"momentum drift {sd['momentum_drift']:.1e}")
    what = "an initial nutation and modal displacement" if sim.has_nutation else "an initial modal displacement"
    if not sim.modal.shape[1]:
        what = "an initial nutation"
    envelope = "raw signals thin beneath their envelopes" + (", the nutation cone half-angle from the simulated "
                                                              "momentum" if sim.has_nutation else "")
    return (f"Time response from {what} ({plots.model_text(sim)}); {envelope}"
            + (f"; {'; '.join(items)}" if items else "") + ".")


def render_html(review, progress=None, display=None) -> str:
    """The report page for a :class:`dualspin.review.Review`; inputs in the units of ``display`` (a
    :class:`dualspin.display.Display`, default: the configuration's own units)."""
    from .display import Display

    D = display or Display(review.design.raw)
    step = (lambda: progress.update(1)) if progress else (lambda: None)  # noqa: E731
    d, a = review.design, review.analysis
    ad = a.to_dict()
    lp = ad["loop"]
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>dualspin report: {html.escape(d.name)}</title><style>{CSS}</style></head><body>",
             f"<h1>{html.escape(d.name or 'dualspin design report')}</h1>",
             f"<p class='meta'>dualspin {__version__} &middot; {html.escape(d.source)} &middot; "
             f"{_dt.datetime.now().strftime('%Y-%m-%d %H:%M')} &middot; method of Slafer &amp; Marbach (1975)</p>",
             "<h2>Verdict</h2><div class='verdicts'>"]
    for label, md in review.verdicts:
        head, bullets = verdict_summary(label, md)
        items = "".join(f"<li>{html.escape(x)}</li>" for x in bullets)
        parts.append(f"<div class='card {'ok' if md['verdict']['stable'] else 'bad'}'><h3>{html.escape(head)}</h3>"
                     f"<ul>{items}</ul></div>")
    loop_ok = lp["closed_loop_stable"]
    margins = "".join(f"<li>{html.escape(k)}: {html.escape(v)}</li>" for k, v in loop_rows(lp)[:-1])
    parts.append(f"<div class='card {'ok' if loop_ok else 'bad'}'><h3>Whole closed loop: "
                 f"{'every root stable' if loop_ok else 'UNSTABLE: at least one closed-loop root in the right half plane'}"
                 f"</h3><ul>{margins}</ul></div></div>")
    parts.append("<h2>Vehicle and loop</h2>" + _table(["quantity", "as designed", "derived"], _vehicle_rows(d, D)))
    parts.append(_table(["loop (rigid body H = G/(Izz s^2))", "value"],
                        [[html.escape(k), html.escape(v)] for k, v in loop_rows(lp)]
                        + [["largest real part of the closed-loop roots", _num(lp["max_real_part"], "{:.4g}", "1/s")]]))
    parts.append("<h2>Results: published, corrected and exact</h2>")
    parts.append(_table(["mode", "r or rho", "A", "phi", "tau published", "tau corrected", "tau exact",
                         "tau net exact", "zeta published", "zeta corrected", "zeta exact", "zeta net exact",
                         "loop", "stable (net)"], _results_rows(ad)))
    parts.append("<p class='meta'>Published, corrected and exact: the despin loop's own interaction (a flexible "
                 "mode's with its structural damping); net: with passive damping, dampers and structural damping. "
                 "'loop': whether the loop damps or drives the mode (sign of its contribution to the exact root).</p>")
    smp = ad.get("sampled")
    if smp:
        parts.append(f"<h2>Sampled-data controller (T = {smp['sample_time_s']:g} s)</h2>")
        parts.append(_table(["mode", "tau exact, z-domain", "tau net exact, z-domain", "sampled closed form",
                             "continuous exact", "continuous net exact", "stable (net)"],
                            [[html.escape(m["name"]), _num(m["tau_exact_s"], unit="s"),
                              _num(m["tau_net_exact_s"], unit="s"),
                              _num(m["tau_closed_form_s"], unit="s"), _num(m["tau_continuous_exact_s"], unit="s"),
                              _num(m["tau_continuous_net_exact_s"], unit="s"),
                              _num(m["stable"])] for m in smp["modes"]]))
        parts.append(f"<p class='meta'>compute delay {smp['compute_delay_s']:g} s, Nyquist "
                     f"{smp['nyquist_rad_s']:.4g} rad/s; closed loop stable (z-domain): "
                     f"{_num(smp['closed_loop_stable'])}. "
                     + " ".join(html.escape(w) for w in smp["warnings"]) + "</p>")
    models = {k: v for k, v in MODELS.items() if k != "sampled" or d.controller.sampling is not None}
    parts.append("<p class='meta'>" + "<br>".join(html.escape(f"{k}: {v}") for k, v in models.items()) + "</p>")
    step()
    parts.append("<h2>Figures</h2>")
    parts.append(_figure(plots.fig3_m_function(review.fig3["curves"], review.fig3["points"],
                                               title="Fig. 3 for this design: signed M(Ā, φ) with the operating points"),
                         "The design's operating points on the signed M(Ā, φ) map of Fig. 3: M < 0 damps "
                         "(180° < φ < 360°), and the closer M is to 0 from below, the shorter τ.",
                         "Fig. 3 map with operating points"))
    step()
    parts.append(_figure(plots.bode_figure(review.response), "Bode plot of H(jw) with the modes marked and the "
                         "damping band 180-360 deg shaded.", "Bode plot"))
    parts.append(_figure(plots.nichols_figure(review.response), "Nichols chart of H(jw): each mode's point must lie "
                         "in the shaded band for the coupling to damp.", "Nichols chart"))
    step()
    parts.append(_figure(plots.locus_figure(review.locus, display=D), "Exact net closed-loop roots of each mode (as "
                         f"the verdicts read them) as the {_key_name(review.locus.key)} goes from 0.1 to 10 times "
                         "nominal (star: nominal).", "Root locus"))
    design_point = design_parameters(d)
    continuous = ("; the continuous-time loop (the sweeps do not model the sampling)"
                  if d.controller.sampling is not None else "")
    for key, sw in review.sweeps.items():
        if key == "spin":
            net = d.vehicle.passive is not None or bool(d.vehicle.dampers)
            fig = plots.sweep_figure(sw, "nutation.damping_ratio_net_exact",
                                     title="Nutation damping vs spin rate (Fig. 6)",
                                     extra=["nutation.damping_ratio_exact"] if net else (), display=D,
                                     design_point=design_point)
            cap = ("Exact nutation damping ratio against rotor spin rate around the design (Fig. 6 as damping, "
                   "finite where τ changes sign)"
                   + (": net of passive damping (solid) and the despin loop alone (dashed)" if net else "")
                   + "; the design marked" + _unstable_note(sw, "nutation") + continuous + ".")
        else:
            i = key[4:]
            fig = plots.sweep_figure(sw, f"flex_modes.{i}.damping_ratio_net_exact",
                                     title=f"Mode {i}: closed-loop damping vs mode frequency (Fig. 9)", display=D,
                                     design_point=design_point)
            cap = (f"Closed-loop damping of mode {i} against its frequency (Fig. 9); the design marked"
                   + _unstable_note(sw, f"flex_modes.{i}") + continuous + ".")
        parts.append(_figure(fig, cap, f"sweep {key}"))
    step()
    sim = review.simulation
    if sim is not None:
        parts.append(_figure(plots.transient_figure(sim, title="Time response", vehicle=d.vehicle),
                             _sim_caption(sim), "Time response"))
    step()
    parts.append("<h2>Inputs as loaded</h2>" + _inputs(d, D))
    parts.append("<p class='meta'>Quantities as given in the configuration, and the SI values the analysis used "
                 "(frequency keys in Hz).</p></body></html>")
    return "".join(parts)
