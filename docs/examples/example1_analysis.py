"""The paper's example 1 (Fig. 5): where the despin loop's phase puts the nutation root.

Left: the phase of the composite loop H(jw) = G(jw)/(Izz^P (jw)^2), with the
band 180-360 deg in which the loop damps a mode shaded and the nutation root
|s_o| marked. Right: the nutation time constant by the paper's formula as
printed, the corrected first-order formula and the exact closed-loop root,
against the 134 s the paper publishes.
"""

import matplotlib.pyplot as plt
import numpy as np

import dualspin

d = dualspin.load_example("paper_despin")
a = dualspin.analyze(d.vehicle, d.controller, d.name)
nut = a.to_dict()["nutation"]

w = np.logspace(-2, 1.5, 600)                         # rad/s
s = 1j * w
G = np.polyval(d.controller.num, s) / np.polyval(d.controller.den, s)
H = G / (d.vehicle.Izz_payload * s**2)
phase = np.degrees(np.unwrap(np.angle(H))) % 360.0    # phi in [0, 360), the paper's convention

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6), gridspec_kw={"width_ratios": [1.6, 1]})
ax1.axhspan(180, 360, color="tab:green", alpha=0.12, label="damping band (180-360 deg)")
ax1.semilogx(w, phase, color="tab:blue", label="arg H(jw)")
ax1.axvline(nut["root_frequency_rad_s"], color="k", ls="--", lw=0.8)
ax1.plot(nut["root_frequency_rad_s"], nut["phase_deg"], "o", color="tab:red",
         label=f"nutation: phi = {nut['phase_deg']:.1f} deg, A = {nut['gain']:.3f}")
ax1.set(xlabel="frequency [rad/s]", ylabel="phase of H [deg]", ylim=(0, 360), yticks=range(0, 361, 90))
ax1.legend(loc="lower left", fontsize=8)
ax1.grid(True, which="both", alpha=0.3)

labels = ["paper", "published\nEq. 15", "corrected", "exact root"]
values = [134.0, nut["tau_published_s"], nut["tau_closed_form_s"], nut["tau_exact_s"]]
bars = ax2.bar(labels, values, color=["0.6", "tab:orange", "tab:blue", "tab:green"])
ax2.bar_label(bars, fmt="%.1f s", fontsize=8)
ax2.set(ylabel="nutation time constant [s]", ylim=(0, 160))
ax2.tick_params(axis="x", labelsize=8)
fig.suptitle("Example 1: r = %.4f, omega_n = %.3f rad/s, 70 rpm" % (nut["r"], nut["frequency_rad_s"]), fontsize=10)
