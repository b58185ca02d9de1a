"""dualspin: active control of dual-spin spacecraft dynamics (Slafer & Marbach 1975).

The despin loop couples to nutation through the payload product of inertia
and to payload flexible modes through their effective inertia; the loop's
gain and phase at the mode frequency decide whether the coupling damps or
drives the mode. This package computes the paper's closed forms (as
published and corrected), the exact closed-loop roots, and reproduces its
examples.

Quick use (in a notebook the results display as tables, ``a.plot()`` draws the loop):

>>> import dualspin
>>> d = dualspin.load_example("paper_despin")
>>> a = dualspin.analyze(d.vehicle, d.controller, "example 1")
>>> a
<Analysis 'example 1': nutation tau 131 s (stable, loop damps), PM 43.6° at 1.1 rad/s>
>>> round(a.nutation.tau_exact, 1), round(a.nutation.tau_closed_form, 1), round(a.nutation.tau_published, 1)
(131.0, 132.0, 130.8)
>>> a.nutation.to_dict()["verdict"]["loop_effect"]
'damps'

Every per-mode number is an attribute of the mode's result and a key of ``to_dict()`` (the
``analyze --json`` object); see :func:`analyze`, :func:`load`, :class:`Controller`.
"""

import importlib
from typing import TYPE_CHECKING

# The public names are imported on first use (PEP 562), so that ``import dualspin.cli`` (the
# ``dualspin`` command's entry point) is cheap and the command installs its signal handling
# before the heavy numerical imports: Ctrl-C during start-up then ends with one line, no traceback.
_EXPORTS = {
    ".analysis": ("Analysis", "FlexModeResult", "LoopResult", "NutationResult", "analyze",
                  "closed_loop_eigenvalues", "mode_roots"),
    ".compensators": ("Controller", "Stage"),
    ".config": ("Design", "design_from_dict", "load", "load_example"),
    ".errors": ("ConfigError", "ConfigFileError", "ControllerError", "DualSpinError", "ModelError"),
    ".core.closedform": ("damping_ratio", "gyrostat_stable", "m_function", "phase_stabilizes", "tau_corrected",
                         "tau_high_gain", "tau_low_gain", "tau_net", "tau_published"),
    ".paper": ("reproduce",),
    ".plant": ("eq6_tf", "eq7_tf", "eq8_tf", "eq24_tf", "plant_tf", "state_space"),
    ".vehicle": ("Damper", "DualSpinVehicle", "FlexMode", "PassiveDamping"),
    ".hardware": ("Acquisition", "Motor", "Sensor"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}

if TYPE_CHECKING:  # pragma: no cover - for static tools; the same names, imported eagerly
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
    from .vehicle import Damper, DualSpinVehicle, FlexMode, PassiveDamping
    from .hardware import Acquisition, Motor, Sensor


def __getattr__(name: str):
    """A public name (imported on first use) or a submodule (``dualspin.plant``)."""
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name], __name__), name)
        globals()[name] = value
        return value
    if not name.startswith("__"):
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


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
    "Damper", "DualSpinVehicle", "FlexMode", "PassiveDamping",
    "Acquisition", "Motor", "Sensor",
    "__version__",
]
