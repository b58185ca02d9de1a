"""Plain-text rendering of analysis results for the terminal."""

from __future__ import annotations

import math

from .analysis import Analysis
from .errors import DualSpinError


def _f(x, fmt="{:.4g}", unit=""):
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, float) and math.isinf(x):
        return "inf (uncoupled)" if x > 0 else "-inf"
    if isinstance(x, float) and x == 0:
        x = 0.0                                   # no "-0.0000%"
    s = fmt.format(x)
    return f"{s} {unit}".rstrip()


def _tau_text(tau: float) -> str:
    if tau is None or not math.isfinite(tau):
        return "undamped"
    return f"tau {tau:.4g} s" if tau > 0 else f"grows with tau {-tau:.4g} s"


def verdict_summary(label: str, d: dict) -> tuple[str, list[str]]:
    """A mode's headline and bullets, worded from its ``verdict`` and row (``analyze --json``);
    the report and the terminal print these, neither decides anything."""
    v = d["verdict"]
    eff, lim = v["loop_effect"], v["limited_by"]
    net = f"net {_tau_text(d['tau_net_exact_s'])}, damping ratio {100 * d['damping_ratio_net_exact']:.3g} %"
    if v["stable"]:
        if eff == "damps":
            how = "damped by the loop" + ("" if lim == "loop" else f" and, more strongly, by its {lim}")
        elif eff == "drives":
            how = f"the loop DRIVES it; only its {lim} keeps it stable"
        else:
            how = f"not affected by the loop; damped by its {lim}"
        head = f"{label}: STABLE, {how} ({net})."
    else:
        if eff == "drives":
            how = "driven by the loop"
        elif eff == "damps":
            how = f"the loop damps it, but its {lim} is stronger"
        else:
            how = "undamped: the loop does not couple to it" if lim == "no damping" else f"driven by its {lim}"
        head = f"{label}: UNSTABLE, {how} ({net})."
    bullets = list(v["advice"])
    bullets.append(f"loop alone: {_tau_text(d['tau_exact_s'])}; first order: {_tau_text(d['tau_closed_form_s'])} "
                   f"(corrected), {_tau_text(d['tau_published_s'])} (as published); net closed form "
                   f"{_tau_text(d['tau_net_closed_form_s'])}")
    return head, bullets


def _sink_rate(x: float) -> str:
    """A body's energy-sink rate as a time constant (signed: negative drives nutation)."""
    return f"tau {1 / x:.4g} s" if x > 0 else f"DRIVES, tau {1 / x:.4g} s"


def vehicle_line(v, display=None) -> str:
    """The vehicle's mass properties and spin, each in its display unit (:mod:`dualspin.display`)."""
    from .display import Display

    D = display or Display()
    if not v.has_nutation:
        return f"single-axis body: Izz_payload {D.text('vehicle.Izz_payload', v.Izz_payload)}"
    keys = ("Ixx", "Iyy", "Izz_payload", "Izz_rotor", "Ixz_payload", "spin_rate")
    return "vehicle: " + ", ".join(f"{k} {D.text('vehicle.' + k, getattr(v, k))}" for k in keys)


def analysis_text(a: Analysis, display=None) -> str:
    """A readable table of the nutation, flex-mode and loop results; inputs echoed in the units of
    ``display`` (a :class:`dualspin.display.Display`; default SI)."""
    d = a.to_dict()
    out = [a.name or "dualspin analysis", "", vehicle_line(a.vehicle, display)]
    rows = []
    n = d["nutation"]
    if n:
        rows += [(None, "NUTATION"),
                 ("r = Ixz^2/(Izz^P Ixx)", _f(n["r"])),
                 ("omega_n (Eq. 5), |s_o| (Eq. 12)", f"{n['frequency_rad_s']:.5g}, {n['root_frequency_rad_s']:.5g} rad/s"),
                 ("A, A-bar, phi = arg H(s_o) (Eq. 14)", f"{n['gain']:.4g}, {n['gain_bar']:.4g}, {n['phase_deg']:.1f} deg"),
                 ("phase rule (180 < phi < 360)", "damps" if n["phase_stabilizes"] else "DRIVES nutation"),
                 ("tau_dcs published Eq. 15", _f(n["tau_published_s"], unit="s")),
                 ("tau_dcs corrected first order", _f(n["tau_closed_form_s"], unit="s")),
                 ("tau_dcs exact root", _f(n["tau_exact_s"], unit="s")),
                 ("damping ratio exact (loop only)", _f(n["damping_ratio_exact"], "{:.4%}")),
                 ("tau_net exact / closed form", f"{_f(n['tau_net_exact_s'], unit='s')} / "
                                                 f"{_f(n['tau_net_closed_form_s'], unit='s')}"),
                 ("damping ratio net exact", _f(n["damping_ratio_net_exact"], "{:.4%}")),
                 ("root identification", f"{n['root_identification']} (separation {n['root_separation']:.3g})")]
        fq = n.get("floquet")
        if fq:
            rows.append(("exact root", f"Floquet exponent of the periodic linear model (rotor damper, period "
                         f"{fq['period_s']:.4g} s; {fq['magnus_steps']} Magnus steps, error "
                         f"{fq['error_per_s']:.2g} 1/s)"))
        es = n.get("energy_sink")
        if es:
            pb = es.get("per_body", {})
            bodies = ", ".join(f"{k} {_sink_rate(x)}" for k, x in pb.items() if x is not None and x != 0)
            rows.append(("damper, energy-sink estimate", f"tau {_f(es['tau_s'], unit='s')} "
                         f"({'stabilizing' if es['stabilizing'] else 'DESTABILIZING'}; coupling {es['coupling']:.3g}, "
                         "valid for coupling << 1)" + (f"; by body: {bodies}" if bodies else "")))
            err = es.get("first_order_error")
            if err is not None and math.isfinite(err):
                rows.append(("energy sink vs exact, loop open", f"exact damper rate {es['exact_rate_per_s']:.4g} 1/s, "
                             f"first-order error {err:+.2%}"))
        if n["tau_passive_s"] is not None:
            ps = n.get("passive") or {}
            srcs = [(label, ps[k]) for k, label in (("time_constant_s", "time_constant"), ("payload_time_constant_s",
                    "payload"), ("rotor_time_constant_s", "rotor")) if ps.get(k) is not None]
            each = "" if [x for x, _ in srcs] in ([], ["time_constant"]) else \
                " (rates add: " + ", ".join(f"{x} {_f(t, unit='s')}" for x, t in srcs) + ")"
            rows += [("tau_passive", _f(n["tau_passive_s"], unit="s") + each),
                     ("Gyrostat condition Eq. 23 (closed form)", _f(n["gyrostat_condition_met"]))]
        rows += [("nutation stable (net, exact)", _f(n["stable"])),
                 ("verdict", _verdict_row(n["verdict"]))]
    for i, f in enumerate(d["flex_modes"]):
        rows += [(None, f"FLEX MODE {i}: {f['frequency_hz']:.5g} Hz"),
                 ("rho = delta^2/Izz^P", _f(f["rho"])),
                 ("K, K-bar, alpha", f"{f['gain']:.4g}, {f['gain_bar']:.4g}, {f['phase_deg']:.1f} deg"),
                 ("phase rule (180 < alpha < 360)", "does not apply (rho = 0)" if f["rho"] == 0 else
                  "damps" if f["phase_stabilizes"] else "DRIVES the mode"),
                 ("damping ratio published Eq. 25", _f(f["damping_ratio_published"], "{:.4%}")),
                 ("damping ratio corrected", _f(f["damping_ratio_closed_form"], "{:.4%}")),
                 ("damping ratio exact root", _f(f["damping_ratio_exact"], "{:.4%}")),
                 ("tau exact", _f(f["tau_exact_s"], unit="s")),
                 ("damping ratio net exact", _f(f["damping_ratio_net_exact"], "{:.4%}")),
                 ("mode stable (net, exact)", _f(f["stable"])),
                 ("verdict", _verdict_row(f["verdict"]))]
        if f.get("repeated"):
            rp = f["repeated"]
            rows.append(("repeated mode", f"with {', '.join(x for x in rp['modes'] if x != f'flex_modes.{i}')} "
                         f"(one uncoupled root); {rp['coupled_member']} carries the coupling rho "
                         f"{rp['rho_total']:.4g}; closed-loop roots (net) "
                         + ", ".join(f"{z['re']:.4g}{z['im']:+.5g}j" for z in rp["net_roots"])))
    lp = d["loop"]
    rows += [(None, "LOOP (margins of the rigid-body loop H = G/(Izz^P s^2))")] + loop_rows(lp)
    smp = d.get("sampled")
    if smp:
        rows.append((None, f"SAMPLED-DATA CONTROLLER: T = {smp['sample_time_s']:g} s, compute delay "
                           f"{smp['compute_delay_s']:g} s, Nyquist {smp['nyquist_rad_s']:.4g} rad/s "
                           "(the sections above are the continuous equivalent)"))
        for m in smp["modes"]:
            rows.append((f"{m['name']} tau exact (z-domain)", f"{_f(m['tau_exact_s'], unit='s')}  (continuous "
                         f"{_f(m['tau_continuous_exact_s'], unit='s')}, sampled closed form "
                         f"{_f(m['tau_closed_form_s'], unit='s')})"))
            rows.append((f"{m['name']} tau net exact (z-domain)", f"{_f(m['tau_net_exact_s'], unit='s')}  (continuous "
                         f"{_f(m['tau_continuous_net_exact_s'], unit='s')}); stable (net): {_f(m['stable'])}"))
        rows.append(("closed loop stable (z-domain)", _f(smp["closed_loop_stable"])))
        if smp.get("loop"):
            rows += [(f"digital loop: {k}", v) for k, v in loop_rows(smp["loop"])[:-1]]
        for wmsg in smp["warnings"]:
            rows.append(("warning", wmsg))
    if d.get("motor"):
        rows += [(None, "MOTOR (saturation check)"), ("motor", motor_text(d["motor"]))]
    w = max(len(k) for k, _ in rows if k)
    for k, val in rows:
        out.append(f"  {k.ljust(w)}  {val}" if k else f"\n{val}")
    return "\n".join(out)


def motor_text(m: dict) -> str:
    """The saturation check of ``analyze --json``'s ``motor`` object in words."""
    if m["demand_n_m"] is None:
        return "no nutation (single-axis body): no saturation check"
    lim = f"{m['torque_limit_n_m']:.4g} N m" if m["torque_limit_n_m"] is not None else "none"
    asks = f"the loop asks {m['demand_n_m']:.4g} N m at w_x = {m['nutation_rate_rad_s']:.4g} rad/s; limit {lim}"
    if m["saturates"]:
        return (f"saturates: {asks} — the decay while saturated is from simulation (dualspin simulate), "
                "not the linear theory")
    return f"within the limit: {asks}"


MAX_LISTED = 8     # crossover frequencies listed in the text output (the JSON has them all)


def margin_text(x, unit: str, fmt: str = "{:.2f}") -> str:
    """A margin: '-' where it does not apply (an unstable rigid loop), 'none' where no change of that
    kind destabilises the loop."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "none"
    return f"{fmt.format(x)} {unit}"


def loop_rows(lp: dict) -> list[tuple[str, str]]:
    """The rows of a ``loop`` object (``analyze --json``, or ``sampled.loop``)."""
    cross = ", ".join(f"{w:.4g} rad/s (PM {margin_text(p, 'deg', '{:.1f}')})"
                      for w, p in zip(lp["crossovers_rad_s"], lp["phase_margins_deg"])) or "none"
    pc = lp["phase_crossovers_rad_s"]
    pcross = ", ".join(f"{w:.4g} rad/s" for w in pc[:MAX_LISTED]) or "none"
    if len(pc) > MAX_LISTED:
        pcross += f", ... ({len(pc)} in all, up to {pc[-1]:.4g} rad/s; every one in --json)"
    return [("rigid loop stable (Nyquist)", _f(lp["rigid_loop_stable"])),
            ("gain margin up / down", f"{margin_text(lp['gain_margin_up_db'], 'dB')} / "
                                      f"{margin_text(lp['gain_margin_down_db'], 'dB')}"),
            ("gain crossovers (phase margin)", cross),
            ("phase crossovers", pcross),
            ("closed loop stable (all roots)", _f(lp["closed_loop_stable"]))]


def _verdict_row(v: dict) -> str:
    effect = {"drives": "the loop DRIVES it", "damps": "the loop damps it",
              "none": "the loop does not affect it"}[v["loop_effect"]]
    return f"{'stable' if v['stable'] else 'UNSTABLE'}; {effect}; limited by {v['limited_by']}"


def tune_table(d, r) -> str:
    """Before and after, side by side."""
    from .config import get_path
    from .design import _format_like

    rows = [("", "before", "after")]
    for f, a, b, ab in zip(r.free, r.x0, r.x, r.at_bound):
        try:
            orig = get_path(d.raw, f.key)
        except DualSpinError:
            orig = None
        mark = f" (AT {ab.upper()} BOUND)" if ab else ""
        rows.append((f.key, str(_format_like(orig, a, f.kind)), str(_format_like(orig, b, f.kind)) + mark))
    label = {"nutation": "nutation tau_net (exact, worst case) [s]",
             "flex": "smallest flexible-mode damping (exact) [%]",
             "all": "smallest damping ratio, all modes (exact) [%]",
             "band": "worst damping over the band and of every mode (exact, net) [%]"}[r.objective]
    conv = (lambda o: f"{-1 / o:.5g}" if o < 0 else "unstable") if r.objective == "nutation" else \
        (lambda o: f"{-100 * o:.4g}")
    rows.append((label, conv(float(r.before.objective[0])), conv(float(r.after.objective[0]))))
    for k, unit in (("phase_margin", "deg"), ("gain_margin", "dB"), ("crossover", "rad/s"),
                    ("stable_band_worst_damping", "%")):
        if k in r.after.metrics:
            s = 100 if unit == "%" else 1
            rows.append((f"{k} [{unit}]", f"{s * float(r.before.metrics[k][0]):.4g}", f"{s * float(r.after.metrics[k][0]):.4g}"))
    rows.append(("constraints met", "yes" if r.before.violation[0] == 0 else "no", "yes" if r.feasible else "no"))
    out = _columns(rows) + "\n  constraints: " + ", ".join(c.describe() for c in r.constraints)
    if any(r.at_bound):
        out += ("\n  a free value on or within 1 % of its bound: the optimum may lie beyond the range; widen it "
                "or accept the bound")
    return out


def _columns(rows) -> str:
    w = [max(len(x[i]) for x in rows) for i in range(3)]
    return "\n".join(f"  {a.ljust(w[0])}  {b.rjust(w[1])}  {c.rjust(w[2])}" for a, b, c in rows)


_UNIT = {"angular_rate": " rad/s", "time": " s"}


def _search_item(f, x: float, ab: str) -> str:
    """A search variable's value, with the bound it sits on."""
    unit = _UNIT.get(f.kind, "")
    bound = f" (AT {ab.upper()} BOUND {f.lo if ab == 'lower' else f.hi:.4g}{unit})" if ab else ""
    return f"{f.key} {x:.4g}{unit}{bound}"


def notch_table(d, n, before_bands, after_bands) -> str:
    """``notch``'s report: the stage, its zeros and poles, and before / after side by side."""
    from .design import loop_margins_of

    r = n.tune
    lo, hi = n.band
    st = n.stage
    zp = lambda roots: ", ".join(f"{f:.4g} Hz (zeta {z:.3g})" for f, z in roots) or "none"  # noqa: E731
    lines = [f"{d.name}: {n.family} notch for mode {n.mode} over {lo:g}-{hi:g} Hz",
             f"  stage: {st['type']} " + ", ".join(f"{k} {v}" for k, v in st.items() if k != "type"),
             f"  zeros {zp(n.zeros)}; poles {zp(n.poles)}",
             "  search: " + ", ".join(_search_item(f, x, ab) for f, x, ab in zip(r.free, r.x, r.at_bound))]
    m0, m1 = loop_margins_of(d), loop_margins_of(n.design)
    cross = lambda m: ", ".join(f"{w:.4g}" for w in m.crossovers_rad_s) or "none"  # noqa: E731
    pms = lambda m: ", ".join(f"{p:.1f}" for p in m.phase_margins_deg) or "-"  # noqa: E731
    bw = lambda ev: f"{100 * float(ev.metrics['band_worst_damping'][0]):.4g}"  # noqa: E731
    bands = lambda b: ", ".join(f"{a:.3g}-{c:.3g} Hz" for a, c in b) or "none"  # noqa: E731
    rows = [("", "before", "after"),
            (f"worst net damping over {lo:g}-{hi:g} Hz [%]", bw(r.before), bw(r.after)),
            ("worst damping, band and every mode [%]", f"{-100 * float(r.before.objective[0]):.4g}",
             f"{-100 * float(r.after.objective[0]):.4g}"),
            ("gain crossovers [rad/s]", cross(m0), cross(m1)),
            ("phase margins [deg]", pms(m0), pms(m1)),
            ("gain margin up / down [dB]", f"{margin_text(m0.gain_margin_up_db, '')}/{margin_text(m0.gain_margin_down_db, '')}",
             f"{margin_text(m1.gain_margin_up_db, '')}/{margin_text(m1.gain_margin_down_db, '')}"),
            ("gain added above the band, most [dB]", "-", f"{float(r.after.metrics['hf_gain'][0]):.3g}"),
            (f"mode {n.mode} stable for frequencies", bands(before_bands), bands(after_bands)),
            ("constraints met", "yes" if r.before.violation[0] == 0 else "no", "yes" if r.feasible else "no")]
    lines.append(_columns(rows))
    lines += [f"  constraint {c.describe()}" for c in r.constraints]
    return "\n".join(lines)
