"""Nutation damping of the paper's example 1 against rotor spin rate, for four payload products of inertia.

A full grid (101 spin rates x 4 values of Ixz^P) through ``dualspin.sweep``,
exact roots (lines) and the corrected first-order closed form (dots): the
data of the paper's Fig. 6, drawn as the damping ratio.
"""

import matplotlib.pyplot as plt
import numpy as np

import dualspin
from dualspin.sweep import parse_vary, sweep

SLUG_FT2 = 1.3558179483314004    # kg m^2
RPM = 2 * np.pi / 60             # rad/s

d = dualspin.load_example("paper_despin")
axes = [parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:101"),
        parse_vary(d, "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:4")]
r = sweep(d, axes, exact=True)
c = r.columns

fig, ax = plt.subplots(figsize=(7, 4))
for ixz in np.unique(c["vehicle.Ixz_payload"]):
    sel = c["vehicle.Ixz_payload"] == ixz
    rpm = c["vehicle.spin_rate"][sel] / RPM
    line, = ax.plot(rpm, 100 * c["nutation.damping_ratio_exact"][sel],
                    label=f"Ixz^P = {ixz / SLUG_FT2:.0f} slug ft²")
    ax.plot(rpm[::5], 100 * c["nutation.damping_ratio_closed_form"][sel][::5], ".", color=line.get_color())
ax.axvline(70, color="k", ls="--", lw=0.8)
ax.annotate("design: 70 rpm", (70, ax.get_ylim()[1]), xytext=(4, -12), textcoords="offset points", fontsize=8)
ax.set(xlabel="rotor spin rate [rpm]", ylabel="nutation damping ratio [%]",
       title="Exact root (lines) and corrected closed form (dots)")
ax.legend(fontsize=8)
ax.grid(True, alpha=0.3)
