"""Random physical vehicles as configuration tables (SI numbers), for the cross-command tests.

Every vehicle is drawn from ``numpy.random.default_rng([SEED, index])``, so each one is
reproducible on its own (``random_config(i)``) whatever else is drawn. The ranges are
physical and chosen so that most loops are closed-loop stable, though not all:

* inertias (kg m^2): transverse ``Ixx``, ``Iyy`` 500-3000, payload spin ``Izz_payload``
  50-400, rotor ``Izz_rotor`` 200-1500, with the triangle inequality of the total
  vehicle's principal inertias respected, and r = Ixz^2/(Izz_payload Ixx) in 0.002-0.18;
* spin rate 20-120 rpm;
* controller ``gain (1 + tau s)(1 + omega_i/s) lowpass2 [lowpass2]`` with its crossover
  w_c at omega_n/(0.7-2) for a dual-spin vehicle (0.3-2 rad/s for a single-axis body), lead
  tau = (2-4)/w_c, integral corner (0.05-0.15) w_c, low-pass corners 3-6 w_c and 6-10 w_c,
  and the gain that puts the rigid-loop crossover near w_c (scaled by 0.6-1.6);
* 0-3 flexible modes, 0.5-20 Hz, total effective inertia up to 20 % of Izz_payload,
  structural zeta 0-0.01;
* optional ``[passive] time_constant``: a dedamper (-3000 to -300 s) or a damper
  (+300 to +3000 s);
* single-axis bodies (``Izz_payload`` and 1-3 flexible modes only);
* sampled controllers (``controller.sample_time`` 0.05-0.2 s, 0-1 flexible modes: the
  z-domain analysis is the slow one) with the nutation frequency and every mode below
  half the Nyquist rate pi/T (no aliasing warnings);
* vehicles with a ``[damper]`` table (a payload spring-mass-dashpot tuned near the
  nutation frequency), kept apart (:func:`damper_config`).
"""

from __future__ import annotations

import math

import numpy as np

SEED = 20240611
RPM = 2 * math.pi / 60

KINDS = ("dual", "dual_passive", "single", "sampled")


def kind_of(index: int) -> str:
    """The kind of vehicle ``index``: a fixed pattern so every kind is represented."""
    return ("dual", "dual_passive", "dual", "single", "dual_passive", "dual", "sampled", "dual_passive",
            "single")[index % 9]


def _inertias(rng, max_omega_n: float = math.inf) -> dict:
    """Dual-spin mass properties (SI) with the triangle inequality and omega_n below ``max_omega_n``."""
    for _ in range(10_000):
        Ixx, Iyy = rng.uniform(500, 3000, 2)
        Izz = rng.uniform(50, 400)
        Izr = rng.uniform(200, 1500)
        spin = rng.uniform(20, 120) * RPM
        Iz_total = Izz + Izr                       # principal spin-axis inertia of the whole vehicle
        tri = (Iz_total <= Ixx + Iyy) and (Ixx <= Iyy + Iz_total) and (Iyy <= Ixx + Iz_total)
        omega_n = Izr * spin / math.sqrt(Ixx * Iyy)
        if tri and omega_n < max_omega_n:
            break
    else:  # pragma: no cover - the ranges make this impossible
        raise RuntimeError("no physical vehicle drawn")
    r = rng.uniform(0.002, 0.18)
    Ixz = math.sqrt(r * Izz * Ixx) * rng.choice([-1.0, 1.0])
    return {"Ixx": float(Ixx), "Iyy": float(Iyy), "Izz_payload": float(Izz), "Izz_rotor": float(Izr),
            "Ixz_payload": float(Ixz), "spin_rate": float(spin)}


def _omega_n(v: dict) -> float:
    """Eq. 5: Izz_rotor spin_rate / sqrt(Ixx Iyy)."""
    return v["Izz_rotor"] * v["spin_rate"] / math.sqrt(v["Ixx"] * v["Iyy"])


def _controller(rng, Izz: float, omega_n: float | None = None) -> dict:
    # a dual-spin loop puts its crossover below the nutation frequency (the lead's band)
    wc = rng.uniform(0.3, 2.0) if omega_n is None else omega_n / rng.uniform(0.7, 2.0)
    tau = rng.uniform(2.0, 4.0) / wc
    gain = Izz * wc / tau * rng.uniform(0.6, 1.6)    # |G(j wc)| / (Izz wc^2) ~ 1: crossover near wc
    stages = [{"type": "lead", "tau": float(tau)},
              {"type": "integral", "omega": float(rng.uniform(0.05, 0.15) * wc)},
              {"type": "lowpass2", "omega": float(rng.uniform(3.0, 6.0) * wc), "zeta": float(rng.uniform(0.5, 0.8))}]
    if rng.random() < 0.6:
        stages.append({"type": "lowpass2", "omega": float(rng.uniform(6.0, 10.0) * wc),
                       "zeta": float(rng.uniform(0.3, 0.6))})
    return {"gain": float(gain), "stages": stages}


def _modes(rng, n: int, Izz: float, max_hz: float = 20.0) -> list[dict]:
    if n == 0:
        return []
    total = rng.uniform(0.01, 0.2)                   # total effective inertia / Izz_payload
    share = rng.dirichlet(np.ones(n))
    out = []
    for k in range(n):
        rho = total * share[k]
        # log-uniform zero frequency omega_f / 2 pi, its pole omega_f / sqrt(1 - rho) below max_hz
        hz = math.exp(rng.uniform(math.log(0.5), math.log(max_hz * math.sqrt(1 - rho))))
        out.append({"frequency": float(hz), "effective_inertia": float(rho * Izz),
                    "zeta": float(rng.uniform(0.0, 0.01))})
    return out


def random_config(index: int) -> dict:
    """Vehicle ``index`` as a configuration table (bare numbers: SI, Hz for ``frequency``)."""
    rng = np.random.default_rng([SEED, index])
    kind = kind_of(index)
    d = {"name": f"random vehicle {index} ({kind})"}
    if kind == "single":
        Izz = float(rng.uniform(50, 400))
        d["vehicle"] = {"Izz_payload": Izz}
        d["controller"] = _controller(rng, Izz)
        d["flex_modes"] = _modes(rng, int(rng.integers(1, 4)), Izz)
        return d
    T = float(rng.uniform(0.05, 0.2)) if kind == "sampled" else None
    nyq = math.pi / T if T else math.inf
    v = _inertias(rng, 0.45 * nyq)
    d["vehicle"] = v
    d["controller"] = _controller(rng, v["Izz_payload"], _omega_n(v))
    if T:
        d["controller"]["sample_time"] = T
    d["flex_modes"] = _modes(rng, int(rng.integers(0, 2 if T else 4)), v["Izz_payload"],
                             min(20.0, 0.45 * nyq / (2 * math.pi)))
    if not d["flex_modes"]:
        del d["flex_modes"]
    if kind == "dual_passive" or (kind == "sampled" and rng.random() < 0.5):
        tp = rng.uniform(300.0, 3000.0)
        d["passive"] = {"time_constant": float(-tp if rng.random() < 0.6 else tp)}
    return d


def damper_config(index: int) -> dict:
    """A dual-spin vehicle with a payload ``[damper]`` (and no ``[passive]`` table)."""
    rng = np.random.default_rng([SEED, 1000 + index])
    v = _inertias(rng)
    d = {"name": f"random damper vehicle {index}"}
    d["vehicle"] = v
    omega_n = _omega_n(v)
    d["controller"] = _controller(rng, v["Izz_payload"], omega_n)
    m = float(rng.uniform(2.0, 10.0))
    k = m * (omega_n * rng.uniform(0.8, 1.2)) ** 2
    d["damper"] = {"mass": m, "position": [0.0, float(rng.uniform(0.5, 1.5)), float(rng.uniform(0.3, 1.0))],
                   "axis": [1.0, 0.0, 0.0], "stiffness": float(k),
                   "damping": float(2 * rng.uniform(0.05, 0.3) * math.sqrt(k * m))}
    return d
