"""The numeric core of dualspin: pure numpy/scipy/numba, SI floats and arrays, no units, no keys.

Nothing here imports anything else of dualspin. Models turn themselves into the
core's parameter arrays (:class:`~dualspin.core.plant.PlantParams`,
:class:`~dualspin.core.charfn.Batch`); the studies above call these functions.

=================  ===========================================================================
module             what
=================  ===========================================================================
``closedform``     Eqs. (12)-(25): M, tau as published and corrected, limits, passive damping
``plant``          dipoles, stiffness polynomials and state matrices of the linear plant
``controller``     stage coefficients, polynomial helpers, Pade, canonical realisation
``charfn``         the batch of N designs and its characteristic function (dual numbers)
``solve``          the one vectorised root solver: Newton, continuation, eigenvalue check
``margins``        loop margins from the exact frequency response, for one loop or N
``sampled``        z-domain closed loop of a sampled-data controller, its roots and closed form
``nonlinear``      compiled nonlinear right-hand side and integrator
``fit``            decay and modal-damping fits of time histories
``attitude``       the nutation cone angle of a momentum history
=================  ===========================================================================
"""
