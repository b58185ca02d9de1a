"""Controller arithmetic on coefficient lists: stages, products, Horner, Pade, canonical form.

The loop convention is the paper's Eq. (10) with negative feedback,
``T_z = -G(s) theta_z``. Coefficient lists are highest power first; every
entry may be a float or an array over N designs (or a dual number).
"""

from __future__ import annotations

import math

import numpy as np

PADE_ORDER = 8       # the one order of the Pade approximant of a transport delay in state-space models


def stage_coefficients(stype: str, p: dict) -> tuple[list, list]:
    """Numerator and denominator coefficients (highest power first) of a rational stage.

    No validation; every parameter may be a float or an array (a batch of
    designs), and so is every coefficient returned. ``tf`` takes lists.
    """
    if stype == "lead":
        return [p["tau"], 1.0], [1.0]
    if stype == "leadlag":
        return [p["tau1"], 1.0], [p["tau2"], 1.0]
    if stype == "integral":
        return [1.0, p["omega"]], [1.0, 0.0]
    if stype == "lowpass1":
        return [p["omega"]], [1.0, p["omega"]]
    if stype == "lowpass2":
        w, z = p["omega"], p["zeta"]
        return [w * w], [1.0, 2 * z * w, w * w]
    if stype == "biquad":
        wn, zn, wd, zd = p["omega_num"], p["zeta_num"], p["omega_den"], p["zeta_den"]
        k = wd * wd / (wn * wn)
        return [k, k * 2 * zn * wn, k * wn * wn], [1.0, 2 * zd * wd, wd * wd]
    if stype == "notch":
        w, zn, zd = p["omega"], p["zeta_num"], p["zeta_den"]
        return [1.0, 2 * zn * w, w * w], [1.0, 2 * zd * w, w * w]
    if stype == "tf":
        return list(p["num"]), list(p["den"])
    raise ValueError(f"unknown stage type {stype!r}")


def poly_mul(a: list, b: list) -> list:
    """Product of two polynomials given as coefficient lists (entries may be arrays)."""
    out = [0.0] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] = out[i + j] + x * y
    return out


def horner(coefs: list, s):
    """Polynomial (coefficient list, highest first; entries scalars, arrays or dual numbers) at ``s``."""
    p = coefs[0] + 0 * s
    for c in coefs[1:]:
        p = p * s + c
    return p


def pade_coefficients(T, order: int):
    """Pade approximant of exp(-s T) of ``order``: (num, den) coefficient lists, highest first."""
    c = [math.factorial(2 * order - j) * math.factorial(order)
         / (math.factorial(2 * order) * math.factorial(j) * math.factorial(order - j)) for j in range(order + 1)]
    T = np.asarray(T, float)
    num = [c[j] * (-T) ** j for j in range(order, -1, -1)]
    den = [c[j] * T**j for j in range(order, -1, -1)]
    return num, den


def canonical_matrices(num: list, den: list, delay, n: int, pade_order: int = PADE_ORDER):
    """``n`` controllers G = num/den exp(-s delay) (coefficient lists of scalars or (n,) arrays,
    highest power first, den monic) in controllable canonical form, stacked:
    (Ac (N, k, k), Cc (N, k), Dc (N,)) with Bc = e_1, i.e. x_c' = Ac x_c + e_1 theta and
    G theta = Cc x_c + Dc theta; a delay enters by its Pade approximant of ``pade_order``."""
    num, den = list(num), list(den)
    if np.any(delay):
        pn, pd = pade_coefficients(delay, pade_order)
        num, den = poly_mul(num, pn), poly_mul(den, pd)
        lead = den[0]
        num, den = [x / lead for x in num], [x / lead for x in den]
    N, k = n, len(den) - 1
    num = [np.broadcast_to(x, (N,)) for x in [0.0] * (len(den) - len(num)) + num]
    den = [np.broadcast_to(x, (N,)) for x in den]
    Dc = np.array(num[0], float)
    Ac = np.zeros((N, k, k))
    if k:
        Ac[:, 0, :] = -np.stack(den[1:], axis=-1)
        Ac[:, 1:, :-1] = np.eye(k - 1)
    # strictly proper remainder num - Dc den: coefficients of s^{k-1} .. s^0
    Cc = np.stack([num[i] - Dc * den[i] for i in range(1, k + 1)], axis=-1) if k else np.zeros((N, 0))
    return Ac, Cc, Dc
