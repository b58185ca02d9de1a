"""Attitude measures of a time history: the nutation cone angle.

Pure numpy. One definition, used by the time-domain Monte Carlo
(:mod:`dualspin.tdmc`) and available to the simulation's figures.
"""

from __future__ import annotations

import numpy as np


def cone_angle(H_body) -> np.ndarray:
    """Nutation cone half-angle: the angle between the total angular momentum and the payload z axis.

    With the momentum's payload-frame components H = (H_x, H_y, H_z), the half-angle of the cone the
    payload spin axis sweeps about the (inertially fixed) momentum vector is

        theta = atan2(sqrt(H_x^2 + H_y^2), H_z),

    the classical nutation angle of a spinning body (Kaplan, *Modern Spacecraft Dynamics and
    Control*, 1976, Sec. 3.4; Hughes, *Spacecraft Attitude Dynamics*, 1986, Ch. 4). It needs no
    small-angle assumption and no inertia matrix: the rotor's, the modes' and the dampers' shares of
    H are all in its components.

    Parameters
    ----------
    H_body : array_like (..., 3)
        Angular momentum about the centre of mass in payload-frame components (N m s), any leading
        shape (samples, runs x samples, ...).

    Returns
    -------
    ndarray (...)
        The half-angle (rad), in [0, pi].

    Examples
    --------
    >>> float(np.degrees(cone_angle([0.0, 1.0, 1.0])))
    45.0
    """
    H = np.asarray(H_body, float)
    return np.arctan2(np.hypot(H[..., 0], H[..., 1]), H[..., 2])
