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
from .units import si_unit
from .vehicle import SLUG_FT2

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


def _vehicle_rows(design) -> list:
    v = design.vehicle
    rows = [["Izz_payload", _num(v.Izz_payload / SLUG_FT2, unit="slug ft^2"), _num(v.Izz_payload, unit="kg m^2")]]
    if v.has_nutation:
        for k in ("Ixx", "Iyy", "Izz_rotor", "Ixz_payload"):
            x = getattr(v, k)
            rows.append([k, _num(x / SLUG_FT2, unit="slug ft^2"), _num(x, unit="kg m^2")])
        rows.append(["spin_rate", _num(v.spin_rate * 60 / (2 * math.pi), unit="rpm"), _num(v.spin_rate, unit="rad/s")])
        rows.append(["omega_n (Eq. 5)", "", _num(v.omega_n, unit="rad/s")])
        rows.append(["r (coupling)", "", _num(v.r, "{:.5g}")])
        rows.append(["Gyrostat (Izz_rotor < I_T)", "", _num(v.is_gyrostat)])
    for i, (m, rho) in enumerate(zip(v.flex_modes, v.rhos)):
        rows.append([f"mode {i}", _num(m.frequency, unit="Hz"),
                     f"delta^2 {_num(m.effective_inertia, unit='kg m^2')}, rho {_num(rho, '{:.4g}')}, zeta {_num(m.zeta, '{:.4g}')}"])
    if v.passive:
        rows.append(["passive time constant", "", _num(v.passive.time_constant, unit="s")])
    if v.damper:
        dm = v.damper
        rows.append(["damper", _num(dm.mass, unit="kg"),
                     f"at {dm.position} m along {tuple(round(x, 4) for x in dm.axis)}, k {dm.stiffness:g} N/m, c {dm.damping:g} N s/m"])
    return [[html.escape(r[0])] + r[1:] for r in rows]


def _inputs(design) -> str:
    rows = []
    for k, val in design_parameters(design).items():
        try:
            unit = si_unit(parameter_kind(design, k))
        except Exception:  # noqa: BLE001 - display only
            unit = ""
        rows.append([html.escape(k), html.escape(_as_given(design.raw, k)), _num(val, "{:.8g}", unit)])
    return _table(["key", "as given", "SI value"], rows)


def _as_given(raw: dict, key: str) -> str:
    from .config import get_path
    try:
        return str(get_path(raw, key))
    except Exception:  # noqa: BLE001 - display only
        return ""


def render_html(review, progress=None) -> str:
    """The report page for a :class:`dualspin.review.Review`."""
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
    parts.append("<h2>Vehicle and loop</h2>" + _table(["quantity", "as designed", "SI / derived"], _vehicle_rows(d)))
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
    parts.append("<p class='meta'>" + "<br>".join(html.escape(f"{k}: {v}") for k, v in MODELS.items()) + "</p>")
    step()
    parts.append("<h2>Figures</h2>")
    parts.append(_figure(plots.fig3_m_function(review.fig3["curves"], review.fig3["points"],
                                               title="Fig. 3 for this design: |M(A, phi)| with the operating points"),
                         "The design's operating point on the M(A-bar, phi) map of Fig. 3 (lower |M| = stronger damping).",
                         "Fig. 3 map with operating points"))
    step()
    parts.append(_figure(plots.bode_figure(review.response), "Bode plot of H(jw) with the modes marked and the "
                         "damping band 180-360 deg shaded.", "Bode plot"))
    parts.append(_figure(plots.nichols_figure(review.response), "Nichols chart of H(jw): each mode's point must lie "
                         "in the shaded band for the coupling to damp.", "Nichols chart"))
    step()
    parts.append(_figure(plots.locus_figure(review.locus), f"Exact net closed-loop roots of each mode (as the verdicts read them) as "
                         f"{review.locus.key} goes from 0.1 to 10 times nominal (star: nominal).", "Root locus"))
    for key, sw in review.sweeps.items():
        if key == "spin":
            net = d.vehicle.passive is not None or d.vehicle.damper is not None
            fig = plots.sweep_figure(sw, "nutation.tau_net_exact_s" if net else "nutation.tau_exact_s",
                                     title="Nutation time constant vs spin rate (Fig. 6)",
                                     extra=["nutation.tau_exact_s"] if net else ())
            cap = ("Exact nutation time constant against rotor spin rate around the design (Fig. 6)"
                   + (": net of passive damping (solid) and the despin loop alone (dashed)." if net else "."))
        else:
            i = key[4:]
            fig = plots.sweep_figure(sw, f"flex_modes.{i}.damping_ratio_exact",
                                     title=f"Mode {i}: closed-loop damping vs mode frequency (Fig. 9)")
            cap = f"Closed-loop damping of mode {i} against its frequency, stability boundaries dashed (Fig. 9)."
        parts.append(_figure(fig, cap, f"sweep {key}"))
    step()
    sim = review.simulation
    if sim is not None:
        sd = sim.to_dict()
        parts.append(_figure(plots.transient_figure(sim, title=f"Time response ({sd['model']} model)"),
                             f"Time response from an initial disturbance ({sd['model']} model); fitted nutation tau "
                             f"{_num(sd['tau_fit_s'], unit='s')}, mode damping "
                             f"{', '.join(_num(100 * z, '{:.4f}', '%') for z in sd['flex_damping_fit'] if z is not None)}, "
                             f"momentum drift {sd['momentum_drift']:.1e}.".replace("&ndash;", "-"), "Time response"))
    step()
    parts.append("<h2>Inputs as loaded</h2>" + _inputs(d))
    parts.append("<p class='meta'>Quantities as given in the configuration, and the SI values the analysis used "
                 "(frequency keys in Hz).</p></body></html>")
    return "".join(parts)
