"""The one results table: every per-mode result for N design points, and each mode's verdict.

:func:`mode_table` turns the core's closed forms and exact roots of a batch into
columns named as in ``analyze --json`` and flattened with dots
(``nutation.tau_exact_s``, ``flex_modes.0.damping_ratio_net_exact``).
``analyze`` is row 0 of this table (:func:`row`), a sweep and a Monte Carlo run
are its columns, and the report, the text output, ``tune`` and ``notch`` read
it: no other module computes a time constant, a damping ratio, ``stable`` or a
verdict.

Per mode, side by side:

* ``tau_published_s`` the paper's Eq. (15)/(25) as printed; ``tau_closed_form_s``
  the corrected first-order form; ``tau_exact_s`` -1/Re of the exact root.
  These are the **despin loop's** own values for nutation; a flexible mode's
  include its structural damping (by Eq. 20 for the closed forms; ``tau_dcs_*``
  are the interaction alone).
* ``tau_net_closed_form_s``, ``tau_net_exact_s``, ``damping_ratio_net_*``: the
  **net** values, with passive damping and structural damping (Eqs. 20-21 for
  the closed form, the exact root of the plant that includes them).
* ``stable`` is net: the exact net root in the left half plane (the net closed
  form's sign without exact roots).
* ``repeated_group`` (flexible modes): the index of the coupled member of the mode's group of
  repeated modes (its own index when it is not repeated). Repeated modes (one uncoupled root)
  are rotated first (:func:`~dualspin.core.solve.repeated_modes`): one member (the last in
  order of frequency, then index) carries its whole coupling (``rho`` is then the group's), the others are uncoupled (``rho`` 0)
  and keep their open-loop root.
* ``loop_rate_per_s``: the loop's contribution to the decay rate, -(Re s_net -
  Re s_open), with s_open the mode's root with the loop open; positive means
  the loop damps the mode. The verdict's ``loop_effect`` is its sign.
* **Rotor dampers** make the linear model periodic at the relative spin rate
  (:func:`~dualspin.core.plant.periodic_matrices`): the nutation's net and loop-open roots
  are then the Floquet exponents of the periodic model (:mod:`dualspin.core.floquet`),
  continued from the time-invariant roots without the rotor dampers (their mass averaged
  over a revolution in the inertias); ``floquet_period_s`` is the period (NaN where the
  root is an eigenvalue) and ``floquet_error_per_s`` the estimated error of the exponent.
  The loop-only columns lock every damper (the time-invariant model) and the flexible
  modes keep the time-invariant roots: the rotor dampers reach the payload's spin axis
  only through Ixz and the nutation.
* Energy sink (nutation, :func:`~dualspin.core.closedform.energy_sink_terms`, dampers on
  either body): ``energy_sink_tau_s``, ``energy_sink_coupling``, the bodies' shares
  ``energy_sink_payload_rate_per_s`` / ``energy_sink_rotor_rate_per_s`` (signed; 0 without
  a damper on that body), and with exact roots the loop-open check:
  ``energy_sink_exact_rate_per_s`` = -(Re s_open(dampers) - Re s_open(no dissipation)),
  the dampers' exact loop-open contribution (passive time constants off), and
  ``energy_sink_first_order_error`` = (the loop-open estimate - it) / |it|. All NaN without
  a damper.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .core import closedform as ix
from .core.solve import (
    METHOD_NAMES,
    closed_forms,
    damping_ratio_of_root,
    exact_roots,
    nutation_energy_sink,
    open_loop_roots,
    repeated_modes,
    tau_of_root,
)

# relative size of the loop's contribution to the root below which the loop has no effect
NO_EFFECT = 1e-9


def mode_table(modes, loop_roots=None, net_roots=None, open_roots=None, eq24_roots=None) -> dict:
    """Result columns of every mode (see the module docstring), flattened ``mode.key``.

    ``modes``: :func:`~dualspin.core.solve.closed_forms` of the batch; ``loop_roots`` /
    ``net_roots``: :func:`~dualspin.core.solve.exact_roots` without / with passive damping (None: closed
    forms only; ``net_roots`` None means there is no passive damping, so the net root is the loop's);
    ``open_roots``: :func:`~dualspin.core.solve.open_loop_roots`; ``eq24_roots``: exact roots of the
    paper's Eq. (24) plant.
    """
    out = {}
    for k, m in enumerate(modes):
        cols = _mode_columns(m, None if loop_roots is None else loop_roots[k],
                             None if net_roots is None else net_roots[k],
                             None if open_roots is None else open_roots[k],
                             None if eq24_roots is None else eq24_roots[k])
        out.update({f"{m.name}.{c}": np.asarray(v) for c, v in cols.items()})
    return out


def _mode_columns(m, root, root_net, root_open, root24) -> dict:
    A = np.abs(m.H)
    A_bar = ix.gain_bar(A, m.coupling)
    phi = ix.loop_phase(m.H)
    rootf = m.s_o.imag
    c = {}
    if m.is_nutation:
        tp, tc = m.tau_published, m.tau_corrected
        sink = m.tau_sink if m.tau_sink is not None else np.full(np.shape(tc), np.inf)
        tnet = ix.tau_net(ix.tau_net(tc, m.tau_extra), sink)      # Eq. 20 with the dampers' energy sink
        c.update({"r": m.coupling, "frequency_rad_s": m.omega})
    else:
        c.update({"frequency_hz": m.omega / (2 * np.pi), "rho": m.coupling, "zeta_structural": m.zeta,
                  "tau_dcs_published_s": m.tau_published, "tau_dcs_closed_form_s": m.tau_corrected,
                  "tau_structural_s": m.tau_extra})
        tp, tc = ix.tau_net(m.tau_published, m.tau_extra), ix.tau_net(m.tau_corrected, m.tau_extra)
        tnet = tc
    c.update({"root_frequency_rad_s": rootf, "gain": A, "gain_bar": A_bar, "phase_deg": np.degrees(phi),
              "M": m.M, "phase_stabilizes": m.H.imag < 0,   # sin(phi) < 0, Eq. 17
              "tau_published_s": tp, "tau_closed_form_s": tc,
              "damping_ratio_published": ix.damping_ratio(tp, m.omega),
              "damping_ratio_closed_form": ix.damping_ratio(tc, rootf),
              "tau_net_closed_form_s": tnet,
              "damping_ratio_net_closed_form": ix.damping_ratio(tnet, rootf)})
    if m.is_nutation:
        c["tau_high_gain_s"], c["tau_low_gain_s"] = ix.tau_gain_limits(m.coupling, m.omega, A_bar, phi)
        c["tau_passive_s"] = np.where(np.isinf(m.tau_extra), np.nan, m.tau_extra)   # nan: no passive damping
        c["energy_sink_tau_s"] = np.where(np.isinf(sink), np.nan, sink)              # nan: no damper
        c["energy_sink_coupling"] = (m.sink_coupling if m.sink_coupling is not None
                                     else np.full(np.shape(tc), np.nan))
        c["tau_net_s"] = tnet
        if np.any(np.isfinite(m.tau_extra)):          # Eq. 23 applies with passive damping only
            c["gyrostat_condition_met"] = ix.gyrostat_stable(tc, m.tau_extra)
    stable = tnet > 0
    if root is not None:
        s = root.root
        c.update({"tau_exact_s": tau_of_root(s), "damping_ratio_exact": damping_ratio_of_root(s),
                  "root_re": s.real, "root_im": s.imag, "root_method": root.method})
    if root is not None or root_net is not None:
        sn = root_net.root if root_net is not None else root.root
        c.update({"tau_net_exact_s": tau_of_root(sn), "damping_ratio_net_exact": damping_ratio_of_root(sn),
                  "net_root_re": sn.real, "net_root_im": sn.imag})
        if root24 is not None:
            c["tau_exact_eq24_s"] = tau_of_root(root24.root)
        if root_open is not None:
            c["open_root_re"], c["open_root_im"] = root_open.real, root_open.imag
            rate = -(sn.real - root_open.real)
            c["loop_rate_per_s"] = np.where(np.abs(rate) <= NO_EFFECT * np.abs(sn), 0.0, rate)
        stable = sn.real < -1e-12 * np.abs(sn)
    c["stable"] = stable
    return c


def stability_columns(columns) -> list[str]:
    """The damping-ratio columns whose sign changes are stability boundaries: loop-only and net."""
    return [k for k in columns if k.endswith(("damping_ratio_exact", "damping_ratio_closed_form",
                                              "damping_ratio_published", "damping_ratio_net_exact",
                                              "damping_ratio_net_closed_form"))]


def mode_names(columns) -> list[str]:
    """The mode prefixes of a table, in order (``nutation``, ``flex_modes.0``, ...).

    Examples
    --------
    >>> mode_names({"nutation.tau_exact_s": [131.0], "nutation.stable": [True], "flex_modes.0.stable": [False]})
    ['nutation', 'flex_modes.0']
    """
    out = []
    for k in columns:
        p = k.rsplit(".", 1)[0]
        if k.endswith(".stable") and p not in out:
            out.append(p)
    return out


def _py(x):
    x = np.asarray(x)
    if x.dtype == bool:
        return bool(x)
    if x.dtype.kind in "iu":
        return int(x)
    return float(x)


def row(columns: dict, name: str, i: int = 0) -> dict:
    """Row ``i`` of mode ``name``: its columns as Python scalars, keyed as in ``analyze --json``
    (with the root as ``{re, im}`` and ``root_identification`` named).

    Examples
    --------
    >>> row({"nutation.tau_exact_s": np.array([131.0, 90.0]), "nutation.stable": np.array([True, False])},
    ...     "nutation", 1)
    {'tau_exact_s': 90.0, 'stable': False}
    """
    pre = name + "."
    d = {k[len(pre):]: _py(np.asarray(v)[i]) for k, v in columns.items() if k.startswith(pre)}
    if "root_re" in d:
        d["root"] = {"re": d["root_re"], "im": d["root_im"]}
        d["net_root"] = {"re": d["net_root_re"], "im": d["net_root_im"]}
        d["root_identification"] = METHOD_NAMES[d["root_method"]]
    return d


# --- verdicts ------------------------------------------------------------------------------------

def verdict(d: dict, coupling_key: str, gain_slope: float | None = None,
            passive_name: str = "passive damping") -> dict:
    """The verdict of one mode from its row ``d`` (exact columns needed).

    ``loop_effect`` is the sign of the loop's contribution to the exact root's real part (loop on
    against loop open, ``loop_rate_per_s``); ``limited_by`` names the contribution that sets the net
    decay (or, when unstable, the one that drives the mode); ``gain_slope`` is d(net decay rate) /
    d(ln gain) of the exact root at the design gain, the direction of the root locus that the gain
    advice follows.
    """
    rate = d.get("loop_rate_per_s", 0.0)
    coupled = d[coupling_key] > 0
    effect = "none" if (not coupled or rate == 0.0) else ("damps" if rate > 0 else "drives")
    net_rate = -d["net_root_re"]
    other = net_rate - rate                        # passive / structural contribution
    other_name = "structural damping" if coupling_key == "rho" else passive_name
    if other < 0:
        other_name = other_name.replace("passive damping", "passive dedamping").replace(
            "structural damping", "structural dedamping")
    stable = bool(d["stable"])
    if stable:
        limited_by = ("loop" if rate >= other else other_name) if effect == "damps" else other_name
    elif effect == "drives" and other >= 0:
        limited_by = "loop"
    elif other < 0 and effect != "drives":
        limited_by = other_name
    elif effect == "none":
        limited_by = "no damping" if net_rate == 0 else other_name
    else:
        limited_by = "loop" if -rate >= -other else other_name
    advice = []
    phi, w = d["phase_deg"], d["root_frequency_rad_s"]
    in_band = 180.0 < phi < 360.0
    if effect == "drives" and not in_band:
        advice.append(f"the loop phase at the mode is {phi:.1f} deg, outside the damping band 180-360 deg: add "
                      f"{180 - phi:.0f} deg of lead or {phi:.0f} deg of lag at {w:.4g} rad/s (a notch or lead/lag "
                      "stage) to make the loop damp it")
    elif effect != "none" and (effect == "damps") != in_band:
        advice.append(f"the loop {effect} the mode although the first-order phase rule (phi = {phi:.1f} deg) says "
                      f"it {'damps' if in_band else 'drives'}: the coupling is beyond first order here; follow the "
                      "exact root locus")
    elif effect == "damps":
        advice.append(f"the loop phase at the mode is {phi:.1f} deg, inside the damping band: {phi - 180:.1f} deg "
                      f"more lag or {360 - phi:.1f} deg more lead at {w:.4g} rad/s would take it out")
    if coupled and gain_slope is not None and math.isfinite(gain_slope) and gain_slope != 0:
        up = gain_slope > 0
        advice.append(f"{'raising' if up else 'lowering'} the loop gain increases the net decay rate "
                      f"(d sigma/d ln K = {gain_slope:+.3g} 1/s along the exact root locus)")
    if not stable and other < 0 and effect == "damps":
        advice.append(f"the loop's damping rate ({rate:.3g} 1/s) is smaller than the {other_name} rate "
                      f"({-other:.3g} 1/s): the loop must exceed it (Eq. 23)")
    tcf = d.get("tau_net_closed_form_s")
    if tcf is not None and math.isfinite(tcf) and (tcf > 0) != stable:
        advice.append(f"the first-order theory (net closed form, Eqs. 20-23) predicts "
                      f"{'stable' if tcf > 0 else 'unstable'} (tau_net {tcf:.4g} s) but the exact root is "
                      f"{'stable' if stable else 'unstable'}: the margin is inside the first-order error")
    if not coupled:
        advice.append(f"{coupling_key} = 0: the loop does not couple to this mode")
    return {"stable": stable, "loop_effect": effect, "limited_by": limited_by, "advice": advice}


# --- evaluating a batch ---------------------------------------------------------------------------

def evaluate_batch(b, exact: bool = True, eq24: bool = False, eigenvalues=None, net_only: bool = False,
                   floquet: dict | None = None):
    """The results table of the batch ``b``: closed forms, and with ``exact`` the exact loop-only,
    net and loop-open roots. Returns ``(columns, roots)`` with ``roots`` = (loop, net) lists of
    :class:`~dualspin.core.solve.RootArrays` (None without ``exact``; net is None without passive
    damping). ``eigenvalues``: the (loop-only, net) closed-loop eigenvalues of the batch
    (:func:`~dualspin.core.solve.closed_loop_eigenvalues`, an eigenvalue problem per point: for single
    designs); with them each root's separation from the other closed-loop roots is reported. ``net_only`` solves the net roots alone
    (the columns ``*_net_exact*`` and ``stable``: what an optimiser needs, a third of the work).
    With rotor dampers the nutation's net and loop-open roots are Floquet exponents (module
    docstring); ``floquet``, a dict, receives their :class:`~dualspin.core.floquet.FloquetRoots`
    (``"net"``, ``"open"``: every exponent of the model, its largest multiplier).

    Examples
    --------
    >>> from dualspin import load_example
    >>> from dualspin.params import one_point
    >>> d = load_example("paper_despin")
    >>> cols, _ = evaluate_batch(one_point(d.vehicle, d.controller))
    >>> round(float(cols["nutation.tau_exact_s"][0]), 1), bool(cols["nutation.stable"][0])
    (131.0, True)
    """
    b, group = repeated_modes(b)
    modes = closed_forms(b)
    groups = {f"flex_modes.{i}.repeated_group": g for i, g in enumerate(group)}
    sink = _energy_sink(b, modes)
    rotor = b.plant.nutation and b.plant.has_rotor_damper
    if not exact:
        return {**mode_table(modes), **groups, **sink}, None
    if net_only:
        net = exact_roots(b, modes, passive=True)
        fl = _floquet_net(b, net, floquet) if rotor else None
        return {**mode_table(modes, None, net), **groups, **sink, **_floquet_columns(b, fl)}, (None, net)
    eig_loop, eig_net = eigenvalues if eigenvalues is not None else (None, None)
    loop = exact_roots(b, modes, passive=False, eigenvalues=eig_loop)
    net = exact_roots(b, modes, passive=True, eigenvalues=eig_net) if b.has_passive else None
    opened = open_loop_roots(b, passive=True)
    fl = None
    if rotor:
        fl = _floquet_net(b, net, floquet)
        from .core import floquet as fq
        fo = fq.exponents(b, opened[0], loop=False)
        opened = [fo.root] + list(opened[1:])
        if floquet is not None:
            floquet["open"] = fo
    if b.plant.nutation:
        nan = np.full(b.n, np.nan)
        sink.update(_sink_check(b, opened[0]) if (b.plant.has_damper or rotor) else
                    {"nutation.energy_sink_exact_rate_per_s": nan, "nutation.energy_sink_first_order_error": nan})
    e24 = exact_roots(b, modes, model="eq24") if eq24 else None
    return {**mode_table(modes, loop, net, opened, e24), **groups, **sink, **_floquet_columns(b, fl)}, (loop, net)


# --- dampers on both bodies: energy sink and Floquet exponents -----------------------------------

def _energy_sink(b, modes) -> dict:
    """The nutation's energy-sink columns for dampers on either body (module docstring), read from
    the nutation mode (:func:`dualspin.core.solve.nutation_energy_sink`, the one computation)."""
    p = b.plant
    if not p.nutation:
        return {}
    nan = np.full(b.n, np.nan)
    m = modes[0]
    return {"nutation.energy_sink_payload_rate_per_s": nan if m.sink_payload_rate is None else m.sink_payload_rate,
            "nutation.energy_sink_rotor_rate_per_s": nan if m.sink_rotor_rate is None else m.sink_rotor_rate}


def _sink_check(b, s_open) -> dict:
    """The energy sink's first-order error with the loop open: its loop-open estimate (H = 0) against
    the dampers' exact loop-open contribution -(Re s_open(dampers, sigma = 0) - Re s_open(none))."""
    p = b.plant
    free = open_loop_roots(b, passive=False)[0]                      # no sigma, dampers locked
    if np.any(np.asarray(p.sigma) != 0):                             # the dampers alone: sigma off
        b0 = replace(b, plant=p._replace(sigma=np.zeros_like(np.asarray(p.sigma, float))))
        s_open = open_loop_roots(b0, passive=True)[0]
        if p.has_rotor_damper:
            from .core import floquet as fq
            s_open = fq.exponents(b0, s_open, loop=False).root
    exact = -(np.real(s_open) - np.real(free))
    tau_open = nutation_energy_sink(p, 0.0, b.n)[0]                  # the estimate with the loop open (H = 0)
    with np.errstate(divide="ignore"):
        est = 1.0 / tau_open
    with np.errstate(divide="ignore", invalid="ignore"):
        err = (est - exact) / np.abs(exact)
    return {"nutation.energy_sink_exact_rate_per_s": np.broadcast_to(exact, (b.n,)),
            "nutation.energy_sink_first_order_error": np.broadcast_to(err, (b.n,))}


def _floquet_net(b, net, out):
    """The nutation's net root replaced by its Floquet exponent (rotor dampers), in place; the
    :class:`~dualspin.core.floquet.FloquetRoots` (also ``out["net"]`` when ``out`` is a dict)."""
    from .core import floquet as fq

    fr = fq.exponents(b, net[0].root, loop=True)
    sep = _floquet_separation(fr)
    net[0] = replace(net[0], root=fr.root, separation=sep if net[0].separation is not None else None,
                     eigen_mismatch=np.zeros(b.n) if net[0].eigen_mismatch is not None else None)
    if out is not None:
        out["net"] = fr
    return fr


def _floquet_separation(fr) -> np.ndarray:
    """Distance from each Floquet root to the nearest other exponent of its model (on the branch
    nearest it, its own conjugate excluded) / |root|."""
    T = fr.period[:, None]
    mu = fr.root[:, None]
    cand = fr.exponents + 2j * np.pi / T * np.round((mu.imag - fr.exponents.imag) * T / (2 * np.pi))
    d = np.abs(cand - mu)
    d[np.arange(d.shape[0]), np.argmin(d, axis=1)] = np.inf
    conj = fr.exponents.conj()
    candc = conj + 2j * np.pi / T * np.round((mu.imag - conj.imag) * T / (2 * np.pi))
    d[np.abs(candc - mu) <= 1e-9 * np.abs(mu)] = np.inf
    return np.min(d, axis=1) / np.abs(fr.root)


def _floquet_columns(b, fr) -> dict:
    """``nutation.floquet_period_s`` and ``nutation.floquet_error_per_s`` (NaN: an eigenvalue)."""
    if not b.plant.nutation:
        return {}
    nan = np.full(b.n, np.nan)
    if fr is None:
        return {"nutation.floquet_period_s": nan, "nutation.floquet_error_per_s": nan}
    return {"nutation.floquet_period_s": np.asarray(fr.period, float),
            "nutation.floquet_error_per_s": np.asarray(fr.error, float)}
