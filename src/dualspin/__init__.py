"""dualspin: active control of dual-spin spacecraft dynamics (Slafer & Marbach 1975).

The despin loop couples to nutation through the payload product of inertia
and to payload flexible modes through their effective inertia; the loop's
gain and phase at the mode frequency decide whether the coupling damps or
drives the mode. This package computes the paper's closed forms (as
published and corrected), the exact closed-loop roots, and reproduces its
examples.

Quick use::

    import dualspin
    d = dualspin.load_example("paper_despin")
    a = dualspin.analyze(d.vehicle, d.controller)
    a.nutation.tau_exact          # 131.0 s
"""

from .analysis import (
    Analysis,
    FlexModeResult,
    LoopResult,
    NutationResult,
    analyze,
    closed_loop_eigenvalues,
    mode_roots,
)
from .compensators import Controller, Stage
from .config import Design, design_from_dict, load, load_example
from .errors import (
    ConfigError,
    ConfigFileError,
    ControllerError,
    DualSpinError,
    ModelError,
)
from .core.closedform import (
    damping_ratio,
    gyrostat_stable,
    m_function,
    phase_stabilizes,
    tau_corrected,
    tau_high_gain,
    tau_low_gain,
    tau_net,
    tau_published,
)
from .paper import reproduce
from .plant import eq6_tf, eq7_tf, eq8_tf, eq24_tf, plant_tf, state_space
from .vehicle import DualSpinVehicle, FlexMode, PassiveDamping

__version__ = "0.1.0"

__all__ = [
    "Analysis", "NutationResult", "FlexModeResult", "LoopResult", "analyze",
    "Controller", "Stage",
    "Design", "design_from_dict", "load", "load_example",
    "DualSpinError", "ConfigError", "ConfigFileError", "ControllerError", "ModelError",
    "m_function", "tau_published", "tau_corrected", "tau_high_gain", "tau_low_gain",
    "tau_net", "gyrostat_stable", "phase_stabilizes", "damping_ratio",
    "reproduce",
    "eq6_tf", "eq7_tf", "eq8_tf", "eq24_tf", "plant_tf", "state_space",
    "closed_loop_eigenvalues", "mode_roots",
    "DualSpinVehicle", "FlexMode", "PassiveDamping",
    "__version__",
]
