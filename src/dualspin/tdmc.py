"""Time-domain Monte Carlo: one simulation per drawn sample, its metrics, P(fail) against requirements.

``dualspin montecarlo CONFIG --simulate linear|nonlinear --duration S --samples N --disperse
KEY=DIST ... [--require EXPR ...]`` draws the samples exactly as the analysis Monte Carlo
(:mod:`dualspin.montecarlo`: per-chunk generators ``numpy.random.default_rng([seed, chunk])``,
non-physical draws redrawn) and, beside the analysis of each sample (the results table: its exact
nutation root ``nutation.tau_exact_s``, ``nutation.tau_net_exact_s``), **simulates** it:

* ``linear``: the closed loop of the analysis (:func:`dualspin.core.solve.closed_loop_matrices`,
  passive damping and dampers in, ideal motor and sensor), augmented with the rotor rate, propagated
  exactly by each sample's matrix exponential on the output grid, all samples of a chunk at once;
* ``nonlinear``: the compiled nonlinear model (:mod:`dualspin.core.nonlinear`, with the motor and
  sensor of ``[motor]`` / ``[sensor]``), all samples of a chunk in one batched integration.

Each run starts as ``dualspin simulate`` does (:func:`initial_state`): payload despun, rotor at its
spin rate, transverse rate ``initial.nutation_rate`` about the payload x axis (default
:data:`~dualspin.simulate.DEFAULT_NUTATION_RATE`), every modal coordinate at
``initial.mode_amplitude``, the inertial Z axis along the angular momentum. Both initial values
may be dispersed like any key, and so may ``motor.*`` and ``sensor.*`` (nonlinear only).

Per sample (:data:`METRICS`; columns of ``--csv`` / ``--out`` beside the drawn values and the
analysis's columns):

* ``tau_fit_s``, ``tau_fit_error_s``: the nutation time constant fitted to omega_x by
  :func:`dualspin.core.fit.fit_mode` at the frequency of the sample's exact net root (the fit
  ``simulate`` makes), and its standard error; ``tau_fit_relative_difference`` = tau_fit /
  ``nutation.tau_net_exact_s`` - 1, the simulation against the linear prediction;
* ``peak_cone_angle_deg``: the largest nutation cone half-angle
  (:func:`dualspin.core.attitude.cone_angle` of the payload-frame angular momentum);
* ``peak_motor_torque_n_m``, ``rms_motor_torque_n_m``: of the despin motor's torque on the payload;
* ``saturation_time_s``: the time the commanded torque exceeds ``motor.torque_limit`` (0 without a
  limit; with ``linear``, the time the linear loop *would* saturate);
* ``settling_time_s``: the time after which the cone angle stays below ``--settle-cone`` (default
  :data:`SETTLE_FRACTION` of the sample's initial cone angle); inf when it does not within the
  run (such samples are left out of its percentiles and counted in ``not_settled``).

The summary adds to the analysis Monte Carlo's (``p_unstable``, ``percentiles`` of the analysis
columns, ``worst``): the percentiles of every metric, ``p_fail`` per ``--require`` expression
(:func:`parse_requirement`), and per requirement the :data:`~dualspin.montecarlo.N_WORST` worst
samples with their drawn values, metrics and the linear prediction beside them.

Reproducibility: the draws, the output grid (:func:`output_grid`, from the chunk's own samples)
and each run depend only on the seed, the chunk size and the chunk's index, never on the worker
that runs it, so any ``--workers`` and ``--dask`` give the same numbers to the last bit.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from .config import MOTOR_KEYS, SENSOR_KEYS, Design
from .errors import ConfigError, ModelError
from .montecarlo import N_WORST, Dispersion, Summary, check_dispersions, design_keys, draw
from .parallel import ordered_map
from .units import cli_quantity, shorten

MODELS = ("linear", "nonlinear")
TD_CHUNK = 64                 # samples per chunk (``--chunk``'s default with ``--simulate``)
DEFAULT_DURATION = 900.0      # s, as ``simulate``
# Accuracy of the Monte Carlo's runs (``simulate`` uses rtol 1e-10, atol 1e-13, 24 samples per period).
# On the paper's example 1 the step is then set by the output grid (the tolerance is met with
# room), and the fitted tau differs from a run at rtol 1e-11 and 24 samples per period by at most
# 8e-7 relative (median 2e-7; benchmarks/bench_td_montecarlo.py measures it): 30 times below the
# nonlinear model's own departure from the linear root at the default amplitude (2.5e-5) and
# 6000 times below the 0.5 % the median fitted tau is checked to. Finer: --samples-per-period 10
# (1e-7, 20 % more steps) or 12.
DEFAULT_RTOL = 1e-7
DEFAULT_ATOL = 1e-10
DEFAULT_SAMPLES_PER_PERIOD = 8    # output samples per period of the fastest mode
SETTLE_FRACTION = 0.1             # default settling threshold: this fraction of the initial cone angle
MAX_OUTPUT_SAMPLES = 200_000      # output samples per run (memory: chunk x samples x states)

METRICS = ("tau_fit_s", "tau_fit_error_s", "tau_fit_relative_difference", "peak_cone_angle_deg",
           "peak_motor_torque_n_m", "rms_motor_torque_n_m", "saturation_time_s", "settling_time_s")
# the linear prediction printed beside each worst sample
PREDICTION = ("nutation.tau_exact_s", "nutation.tau_net_exact_s")
INITIAL_KEYS = {"initial.nutation_rate": "angular_rate", "initial.mode_amplitude": "dimensionless"}


def td_kinds() -> dict[str, str]:
    """The keys only the time-domain Monte Carlo disperses, with their quantity kinds:
    ``initial.*``, ``motor.*`` and ``sensor.*`` (not ``sensor.seed``)."""
    out = dict(INITIAL_KEYS)
    out.update({f"motor.{k}": v for k, v in MOTOR_KEYS.items()})
    out.update({f"sensor.{k}": v for k, v in SENSOR_KEYS.items() if v is not None})
    return out


def parse_disperse(design: Design, text: str) -> Dispersion:
    """:func:`dualspin.montecarlo.parse_disperse` with the keys of :func:`td_kinds` too."""
    from .montecarlo import parse_disperse as parse

    return parse(design, text, td_kinds())


@dataclass(frozen=True)
class TDOptions:
    """What each sample simulates and how (SI)."""

    model: str = "nonlinear"
    duration: float = DEFAULT_DURATION
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    samples_per_period: int = DEFAULT_SAMPLES_PER_PERIOD
    settle_cone_deg: float | None = None      # None: SETTLE_FRACTION of each sample's initial cone angle
    max_steps_per_sample: int = 200           # integrator steps allowed per output sample

    def validate(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"must be one of {', '.join(MODELS)}, got {self.model!r}", "--simulate")
        if not (self.duration > 0 and math.isfinite(self.duration) and self.duration <= 1e6):
            raise ConfigError(f"duration must be positive and at most 1e6 s, got {self.duration!r} s", "--duration")
        from .simulate import check_integrator
        check_integrator(self.rtol, self.atol, self.samples_per_period)
        if self.settle_cone_deg is not None and not (self.settle_cone_deg > 0 and math.isfinite(self.settle_cone_deg)):
            raise ConfigError(f"must be a positive angle in degrees, got {self.settle_cone_deg!r}", "--settle-cone")

    def to_dict(self) -> dict:
        return {"model": self.model, "duration_s": self.duration, "rtol": self.rtol, "atol": self.atol,
                "samples_per_period": self.samples_per_period,
                "settle_cone_deg": self.settle_cone_deg,
                "settle_rule": (f"cone angle below {self.settle_cone_deg:g} deg" if self.settle_cone_deg is not None
                                else f"cone angle below {SETTLE_FRACTION:.0%} of the sample's initial cone angle")}


# --- requirements ----------------------------------------------------------------------------------

# metric -> (unit as written after the value, the quantity kind a value with units is parsed as)
REQUIRABLE = {"tau_fit_s": ("s", "time"), "tau_fit_error_s": ("s", "time"),
              "tau_fit_relative_difference": ("", "dimensionless"),
              "peak_cone_angle_deg": ("deg", "angle"), "cone_angle_deg": ("deg", "angle"),
              "peak_motor_torque_n_m": ("N*m", "torque"), "rms_motor_torque_n_m": ("N*m", "torque"),
              "saturation_time_s": ("s", "time"), "settling_time_s": ("s", "time")}
_OPS = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal, ">": np.greater}
_REQ = re.compile(r"^\s*([a-z_]+)\s*(<=|>=|<|>)\s*(.+?)(?:\s+at\s+(.+?))?\s*$")


@dataclass(frozen=True)
class Requirement:
    """One ``--require`` expression: ``METRIC OP VALUE [at TIME]`` (:func:`parse_requirement`).

    ``limit`` is in the metric's unit (s, deg, N m: the suffix of its name); ``at`` (s) only for
    ``cone_angle_deg``, the cone angle at that time of the run (linear interpolation between
    output samples)."""

    text: str
    metric: str
    op: str
    limit: float
    at: float | None = None

    @property
    def column(self) -> str:
        """The per-sample column the requirement reads."""
        return cone_column(self.at) if self.metric == "cone_angle_deg" else self.metric

    def failed(self, cols: dict) -> np.ndarray:
        """Per sample: the requirement is not met. A metric that could not be measured (NaN: a fit
        that failed, a run that diverged) fails. ``tau_fit_s`` compares decay rates: ``tau_fit_s<=T``
        holds for 0 < tau <= T, so a growing nutation (tau < 0) fails it, and ``>= T`` holds for an
        undamped or growing one."""
        x = np.asarray(cols[self.column], float)
        if self.metric == "tau_fit_s" and self.limit > 0:
            with np.errstate(divide="ignore"):
                rate = 1.0 / x                     # compare 1/tau with 1/T: the operator turns round
            flip = {"<=": ">=", "<": ">", ">=": "<=", ">": "<"}[self.op]
            ok = _OPS[flip](rate, 1.0 / self.limit)
        else:
            ok = _OPS[self.op](x, self.limit)
        return ~ok | np.isnan(x)

    def badness(self, cols: dict) -> np.ndarray:
        """How far each sample is on the failing side (larger is worse): orders the worst samples."""
        x = np.asarray(cols[self.column], float)
        if self.metric == "tau_fit_s":
            with np.errstate(divide="ignore"):
                x = -1.0 / x                      # the least decay rate is the worst
            up = self.op in ("<=", "<")
        else:
            up = self.op in ("<=", "<")
        out = x if up else -x
        return np.where(np.isnan(out), np.inf, out)

    def to_dict(self) -> dict:
        return {"requirement": self.text, "metric": self.metric, "op": self.op, "limit": self.limit,
                "unit": REQUIRABLE[self.metric][0], "at_s": self.at}


def cone_column(at: float) -> str:
    """The per-sample column of the cone angle at time ``at`` (s): ``cone_angle_deg_at_600s``."""
    return f"cone_angle_deg_at_{at:g}s"


def parse_requirement(text: str) -> Requirement:
    """Parse ``METRIC OP VALUE [at TIME]``, e.g. ``"cone_angle_deg<=0.1 at 600s"``,
    ``"tau_fit_s<=300"``, ``"peak_motor_torque_n_m<0.5"``.

    METRIC is one of :data:`REQUIRABLE` (``cone_angle_deg`` needs ``at TIME``, the others take
    none); OP one of ``<=``, ``<``, ``>=``, ``>``; VALUE a number in the metric's unit (the
    suffix of its name), or a quantity with units (``"5 min"``, ``"0.4 ft*lbf"``); TIME a time
    (a bare number is s).

    Raises
    ------
    ConfigError
        Naming ``--require``, for anything else.

    Examples
    --------
    >>> r = parse_requirement("cone_angle_deg<=0.1 at 10 min")
    >>> r.metric, r.op, r.limit, r.at, r.column
    ('cone_angle_deg', '<=', 0.1, 600.0, 'cone_angle_deg_at_600s')
    >>> round(parse_requirement("peak_motor_torque_n_m < 0.5 ft*lbf").limit, 6)      # N m
    0.677909
    """
    where = f"--require {shorten(text)}"
    m = _REQ.match(text) if isinstance(text, str) else None
    if not m:
        raise ConfigError(f"{where}: expected METRIC OP VALUE [at TIME], e.g. 'cone_angle_deg<=0.1 at 600s' "
                          f"(METRIC one of {', '.join(REQUIRABLE)}; OP <=, <, >= or >)", "--require")
    metric, op, value, at = m.groups()
    if metric not in REQUIRABLE:
        raise ConfigError(f"{where}: unknown metric {metric!r}; one of {', '.join(REQUIRABLE)}", "--require")
    unit, kind = REQUIRABLE[metric]
    value = value.strip()
    if unit and value.endswith(unit) and not value[:-len(unit)].strip().endswith(("*", "/")):
        bare = value[:-len(unit)].strip()             # the metric's own unit written out: "0.1 deg"
    else:
        bare = value
    try:
        limit = float(bare)
    except ValueError:
        try:
            si = cli_quantity(value, "--require", kind)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e.message}", "--require") from None
        limit = math.degrees(si) if kind == "angle" else si
    if not math.isfinite(limit):
        raise ConfigError(f"{where}: the limit must be finite", "--require")
    if metric == "cone_angle_deg":
        if at is None:
            raise ConfigError(f"{where}: cone_angle_deg needs 'at TIME' (e.g. 'cone_angle_deg<=0.1 at 600s'); "
                              "or use peak_cone_angle_deg", "--require")
        t = at.strip()
        try:
            when = float(t[:-1]) if t.endswith("s") and not t.endswith(("ms", "us", "ns")) else float(t)
        except ValueError:
            try:
                when = cli_quantity(t, "--require", "time")
            except ConfigError as e:
                raise ConfigError(f"{where}: {e.message}", "--require") from None
        if not (when >= 0 and math.isfinite(when)):
            raise ConfigError(f"{where}: the time must be >= 0 s", "--require")
        return Requirement(text.strip(), metric, op, limit, float(when))
    if at is not None:
        raise ConfigError(f"{where}: 'at TIME' applies to cone_angle_deg only", "--require")
    return Requirement(text.strip(), metric, op, limit)


# --- drawing: the keys the analysis does not know ---------------------------------------------------

def _si(design: Design, values: dict, n: int):
    """``g(key)``: the SI values of ``key`` for the ``n`` samples: drawn, else the design's."""
    from .params import design_parameters

    base = design_parameters(design)

    def g(key, default=None):
        if key in values:
            return np.asarray(values[key], float)
        if key in base:
            return np.full(n, float(base[key]))
        if default is None:
            raise KeyError(key)
        return np.full(n, float(default))
    return g


def _hardware(design: Design, values: dict, n: int, part: str):
    """The samples' :class:`~dualspin.hardware.Motor` or :class:`~dualspin.hardware.Sensor` (a list,
    or None when the design has no such table and none of its keys is drawn)."""
    from dataclasses import replace

    from .hardware import Motor, Sensor

    base = getattr(design, part, None)
    keys = [k for k in values if k.startswith(part + ".")]
    if base is None and not keys:
        return None
    base = base if base is not None else (Motor() if part == "motor" else Sensor())
    if not keys:
        return [base] * n
    return [replace(base, **{k.split(".", 1)[1]: float(values[k][i]) for k in keys}) for i in range(n)]


def _check_td(design: Design):
    """The validity check of the keys :func:`~dualspin.params.make_batch` does not know (``motor.*``,
    ``sensor.*``: the hardware's own checks, :mod:`dualspin.hardware`), for
    :func:`dualspin.montecarlo.draw`."""
    def check(values: dict, valid: np.ndarray):
        n = valid.size
        ok = np.ones(n, bool)
        counts: dict[str, int] = {}
        for part in ("motor", "sensor"):
            keys = [k for k in values if k.startswith(part + ".")]
            if not keys:
                continue
            from dataclasses import replace

            from .errors import DualSpinError
            from .hardware import Motor, Sensor

            base = getattr(design, part, None) or (Motor() if part == "motor" else Sensor())
            sample_time = design.controller.sampling.sample_time if design.controller.sampling else None
            for i in range(n):
                try:
                    h = replace(base, **{k.split(".", 1)[1]: float(values[k][i]) for k in keys})
                    if part == "sensor":
                        h.check(sample_time)
                except DualSpinError as e:
                    if ok[i] and valid[i]:
                        counts[e.key] = counts.get(e.key, 0) + 1
                    ok[i] = False
        return ok, counts
    return check


# --- the output grid and the reference roots -------------------------------------------------------

def output_grid(cols: dict, values: dict, design: Design, opt: TDOptions, n: int,
                sensor_period: float = 0.0) -> tuple[np.ndarray, int]:
    """The chunk's output times and the sensor's sampling stride in them (0: continuous).

    ``opt.samples_per_period`` samples per period of the fastest of the chunk's samples' modes, as
    ``simulate`` chooses its grid (the open-loop nutation frequency |s_o|, each flexible mode's
    omega_f / sqrt(1 - rho), each damper's sqrt(k/m)); with a sampled sensor the step divides its
    period, so the sensor samples fall on output times."""
    freqs = [np.asarray(cols["nutation.root_frequency_rad_s"], float)]
    for i in range(len(design.vehicle.flex_modes)):
        freqs.append(np.asarray(cols[f"flex_modes.{i}.root_frequency_rad_s"], float))
    if design.vehicle.dampers:
        from .params import damper_keys

        g = _si(design, values, n)
        for pre in damper_keys(design):
            freqs.append(np.sqrt(g(f"{pre}.stiffness") / g(f"{pre}.mass")))
    w_max = float(np.max([np.max(f) for f in freqs]))
    dt = 2 * math.pi / w_max / opt.samples_per_period
    every = 0
    if sensor_period > 0:
        every = max(int(math.ceil(sensor_period / dt)), 1)
        dt = sensor_period / every
        steps = int(math.ceil(opt.duration / dt - 1e-9))
        t = np.arange(steps + 1) * dt
    else:
        steps = int(math.ceil(opt.duration / dt))
        t = np.linspace(0.0, opt.duration, steps + 1)
    if t.size > MAX_OUTPUT_SAMPLES:
        raise ConfigError(f"{t.size} output samples per run: the duration is too long for this vehicle's "
                          f"frequencies (limit {MAX_OUTPUT_SAMPLES})", "--duration")
    return t, every


def _references(cols: dict, eig: np.ndarray, n_flex: int, model: str):
    """Per sample the :class:`~dualspin.simulate.Reference` a ``simulate`` run of it is fitted against:
    the exact net roots of its modes (the results table's) and every closed-loop root."""
    from .simulate import Reference

    name = ("exact closed-loop root, net" + ("" if model == "linear" else
                                             " (the small-amplitude limit of the nonlinear model)"))
    out = []
    for i in range(eig.shape[0]):
        roots = {"nutation": complex(cols["nutation.net_root_re"][i], cols["nutation.net_root_im"][i])}
        for j in range(n_flex):
            roots[f"flex_modes.{j}"] = complex(cols[f"flex_modes.{j}.net_root_re"][i],
                                               cols[f"flex_modes.{j}.net_root_im"][i])
        out.append(Reference(name, roots, eig[i]))
    return out


# --- the simulations --------------------------------------------------------------------------------

@dataclass
class Runs:
    """The histories a chunk's metrics need, samples along the first axis (SI).

    ``omega_x`` (N, S); ``H_body`` (N, S, 3) the angular momentum in payload-frame components;
    ``torque`` (N, S) the motor's torque on the payload; ``commanded`` (N, S) the loop's command
    (equal to ``torque`` for an ideal motor); ``end`` (N,) the number of valid samples of each run
    (a run that diverged ends early); ``steps`` (N,) integrator steps."""

    t: np.ndarray
    omega_x: np.ndarray
    H_body: np.ndarray
    torque: np.ndarray
    commanded: np.ndarray
    end: np.ndarray
    steps: np.ndarray


def simulate_linear(b, t: np.ndarray, wx0: np.ndarray, q0: np.ndarray, Izz_rotor: np.ndarray) -> Runs:
    """The batch's linear closed loops from the initial transverse rates ``wx0`` and modal
    coordinates ``q0`` (N,), propagated exactly on the uniform grid ``t``.

    The state of :func:`~dualspin.core.solve.closed_loop_matrices` (plant with passive damping
    and dampers, then the controller) is augmented with the rotor rate change, Izz^R omega_s' =
    -T_z (Eq. 4), as ``simulate``'s linear model is; each sample's transition matrix over one
    step is its matrix exponential, and the N samples advance together. The payload-frame
    momentum is linear in the state: H = M v + e_z (h + Izz^R d omega_s) with M the plant's mass
    matrix and v its velocities (Eqs. 1-3 are dH/dt = T)."""
    from scipy.linalg import expm

    from .core import plant as core_plant
    from .core.solve import closed_loop_matrices, controller_matrices

    p = b.plant
    N = b.n
    nm, nd = len(p.delta2), p.n_dampers
    names = core_plant.state_names(True, nm, nd)
    A = closed_loop_matrices(b, passive=True)
    _, Cc, Dc = controller_matrices(b)
    n, k = len(names), Cc.shape[-1]
    m = n + k
    iz, iw = names.index("theta_z"), names.index("omega_z")
    gain = np.zeros((N, m))                       # G x = Cc x_c + Dc theta_z = -T_z
    gain[:, iz] = np.broadcast_to(Dc, (N,))
    gain[:, n:] = np.broadcast_to(Cc, (N, k))
    Aa = np.zeros((N, m + 1, m + 1))
    Aa[:, :m, :m] = A
    Aa[:, m, :m] = gain / Izz_rotor[:, None]      # Izz^R d(omega_s)' = -T_z
    x0 = np.zeros((N, m + 1))
    x0[:, 0] = wx0
    for i in range(nm):
        x0[:, names.index(f"q{i}")] = q0
    dt = float(t[1] - t[0])
    Phi = expm(Aa * dt)
    X = np.empty((t.size, N, m + 1))
    X[0] = x0
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(1, t.size):
            X[j] = np.matmul(Phi, X[j - 1][:, :, None])[:, :, 0]
    X = X.transpose(1, 0, 2)
    torque = -np.einsum("nsm,nm->ns", X[:, :, :m], gain)
    col = lambda a: np.broadcast_to(np.asarray(a, float), (N,))[:, None]  # noqa: E731
    wx, wy, wz = X[:, :, 0], X[:, :, 1], X[:, :, iw]
    Hx = col(p.Ixx) * wx - col(p.Ixz) * wz
    Hy = col(p.Iyy) * wy
    Hz = col(p.h) + col(p.Izz) * wz - col(p.Ixz) * wx + col(Izz_rotor) * X[:, :, m]
    for i in range(nm):
        Hz = Hz + col(np.sqrt(p.delta2[i])) * X[:, :, names.index(f"q{i}_dot")]
    if nd:
        g = p.damper_coupling * np.sqrt(np.asarray(p.damper_mass, float))[:, None]     # m (b x n), (d, 3, N)
        for j in range(nd):
            ud = X[:, :, names.index(f"u{j}_dot")]
            gj = np.broadcast_to(g[j], (3, N))
            Hx, Hy, Hz = Hx + gj[0][:, None] * ud, Hy + gj[1][:, None] * ud, Hz + gj[2][:, None] * ud
    end = _valid_length(np.abs(X[:, :, :m]).max(axis=2))
    return Runs(t, wx, np.stack([Hx, Hy, Hz], axis=-1), torque, torque, end, np.full(N, t.size - 1))


def _valid_length(size: np.ndarray) -> np.ndarray:
    """Per run (rows of ``size``, the motion's magnitude per sample), the samples before it diverged
    (:data:`~dualspin.simulate.DIVERGED`-fold growth, or not finite), as ``simulate`` cuts a record."""
    from .simulate import DIVERGED

    with np.errstate(invalid="ignore"):
        ref = np.maximum(size[:, :1], 1e-300)
        bad = ~np.isfinite(size) | (size > DIVERGED * ref)
    first = np.where(bad.any(axis=1), np.argmax(bad, axis=1), size.shape[1])
    return np.maximum(first, np.minimum(2, size.shape[1]))


def initial_state(design: Design, b, values: dict, wx0: np.ndarray, q0: np.ndarray, motors=None,
                  sensors=None):
    """Per sample the nonlinear model's parameters and initial state, from the batch ``b`` of the
    samples and their SI ``values``: ``(Y0 (N, n), [Params, ...])``.

    The construction of ``simulate``'s nonlinear run (:func:`dualspin.simulate._nonlinear_params` and
    :func:`dualspin.simulate._nonlinear`), from arrays: the rigid inertia J (the vehicle's less every
    damper's mass at rest, :meth:`dualspin.vehicle.Damper.inertia_at_rest`), the rotor inertia,
    the modes' couplings, damping ratios and frequencies, the controller realisation
    (:func:`~dualspin.core.solve.controller_matrices`), the passive damping rate, the dampers (rows
    of :func:`dualspin.core.nonlinear.pack`, the drawn masses, stiffnesses and dampings), the motor
    and the sensor bias; the state: payload despun with transverse rate ``wx0`` about x, rotor at
    the spin rate, modal coordinates ``q0``, controller at rest, the attitude quaternion taking
    the payload frame to an inertial frame whose Z axis is the angular momentum and whose X axis
    is the projection of the payload x axis."""
    from dataclasses import replace

    from scipy.spatial.transform import Rotation

    from .core import nonlinear as nl
    from .core.solve import controller_matrices
    from .params import damper_keys
    from .simulate import damper_array

    N = b.n
    p = b.plant
    g = _si(design, values, N)
    Ac, Cc, Dc = controller_matrices(b)
    k = Cc.shape[-1]
    Ac, Cc, Dc = np.broadcast_to(Ac, (N, k, k)), np.broadcast_to(Cc, (N, k)), np.broadcast_to(Dc, (N,))
    col = lambda a: np.broadcast_to(np.asarray(a, float), (N,))  # noqa: E731
    Ixx, Iyy, Ixz, Izz = col(p.Ixx), col(p.Iyy), col(p.Ixz), col(p.Izz)
    Izr, spin = g("vehicle.Izz_rotor"), g("vehicle.spin_rate")
    nm = len(p.delta2)
    delta = np.sqrt(np.broadcast_to(p.delta2, (nm, N))) if nm else np.zeros((0, N))
    zeta = np.broadcast_to(p.zeta, (nm, N)) if nm else np.zeros((0, N))
    wf = np.broadcast_to(p.omega_f, (nm, N)) if nm else np.zeros((0, N))
    sigma = col(p.sigma)
    dampers = design.vehicle.dampers
    drawn = [{k: g(f"{pre}.{k}") for k in ("mass", "stiffness", "damping")} for pre in damper_keys(design)]
    params, Y0 = [], None
    for i in range(N):
        J = np.array([[Ixx[i], 0.0, -Ixz[i]], [0.0, Iyy[i], 0.0], [-Ixz[i], 0.0, Izz[i]]])
        extra, Izr_i = {}, float(Izr[i])
        if dampers:     # the rigid parts as DualSpinVehicle.inertia_matrix / rotor_inertia(rigid=True)
            mine = [replace(d, **{k: float(v[i]) for k, v in dr.items()}) for d, dr in zip(dampers, drawn)]
            for d in mine:
                J = J - np.array(d.inertia_at_rest())
            Izr_i -= sum(d.spin_inertia() for d in mine)
            extra["dampers"] = damper_array(mine)
        if motors is not None and not motors[i].is_ideal:
            extra["motor"] = motors[i].core()
        if sensors is not None and sensors[i].bias != 0:
            extra["sensor_bias"] = sensors[i].bias
        P = nl.pack(J, Izr_i, delta[:, i], zeta[:, i], wf[:, i], Ac[i], Cc[i], float(Dc[i]), 1.0,
                    float(sigma[i]), **extra)
        L = P.layout
        if Y0 is None:
            Y0 = np.zeros((N, L.size))
        elif L.size != Y0.shape[1]:
            raise ModelError("the samples' nonlinear models differ in their state layout (a motor lag in "
                             "some samples only?)", "--disperse")
        y0 = Y0[i]
        y0[L.omega] = wx0[i]
        y0[L.rotor_rate] = spin[i]
        y0[L.span("q")] = q0[i]
        y0[L.quaternion] = 1.0
        params.append(P)
    R = np.empty((N, 3, 3))
    for i, P in enumerate(params):
        Hb = nl.momentum_body(Y0[i], P)
        z = Hb / np.linalg.norm(Hb)
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        x /= np.linalg.norm(x)
        R[i] = np.vstack([x, np.cross(z, x), z])          # body -> inertial
    q = Rotation.from_matrix(R).as_quat()                   # [x, y, z, w]
    L = params[0].layout
    Y0[:, L.span("quaternion")] = np.column_stack([q[:, 3], q[:, 0], q[:, 1], q[:, 2]])
    return Y0, params


def simulate_nonlinear(design: Design, b, values: dict, t: np.ndarray, every: int, opt: TDOptions,
                       wx0, q0, motors, sensors, noise_seed) -> Runs:
    """The batch's nonlinear runs (:func:`initial_state`, one compiled
    :func:`dualspin.core.nonlinear.integrate_batch` call) and the histories the metrics need:
    omega_x, the payload-frame momentum, and from :func:`dualspin.core.nonlinear.series` the
    torque on the payload T_z and the loop's command T_c. The motor's own torque is T_z less the
    bearing friction (:meth:`dualspin.hardware.Motor.friction`).

    Sensor noise (a sampled sensor): per run, ``sensor.noise`` times standard normals from
    ``numpy.random.default_rng(noise_seed)`` (the chunk's: [sensor.seed, seed, chunk index]), one
    row per run in sample order."""
    from .core import nonlinear as nl

    Y0, params = initial_state(design, b, values, wx0, q0, motors, sensors)
    N = Y0.shape[0]
    kw = {}
    if every:
        K = (t.size - 1) // every + 1
        sd = np.array([s.noise for s in sensors])
        kw = {"every": every, "noise": sd[:, None] * np.random.default_rng(noise_seed).standard_normal((N, K)),
              "quantization": np.array([s.quantization for s in sensors]), "loop_input": True}
    max_steps = opt.max_steps_per_sample * t.size
    out = nl.integrate_batch(Y0, t, params, opt.rtol, opt.atol, (t[1] - t[0]) / 4, max_steps, **kw)
    Y, steps = out[0], out[1]
    U = out[3] if every else None
    L = params[0].layout
    S = t.size
    H = np.full((N, S, 3), np.nan)
    torque = np.full((N, S), np.nan)
    commanded = np.full((N, S), np.nan)
    motion = np.full((N, S), np.nan)
    for i, P in enumerate(params):
        finite = np.all(np.isfinite(Y[i]), axis=1)
        j = S if finite.all() else max(int(np.argmin(finite)), 1)        # a run that stopped: the samples reached
        Yi = Y[i, :j]
        H[i, :j] = nl._momentum(Yi, P)
        ser = nl.series(Yi, P, None if U is None else U[i, :j])
        tz = ser[:, 3]
        m = motors[i] if motors is not None else None
        if m is not None and (m.friction_viscous or m.friction_coulomb):
            tz = tz - m.friction(Yi[:, L.rotor_rate] - Yi[:, L.omega + 2])
        torque[i, :j] = tz
        commanded[i, :j] = ser[:, 5]
        w = np.abs(Yi[:, L.omega:L.omega + 2]).max(axis=1)
        if L.n_modes:
            w = np.maximum(w, np.abs(Yi[:, L.span("q")]).max(axis=1))
        motion[i, :j] = w
    end = _valid_length(motion)
    return Runs(t, Y[:, :, L.omega], H, torque, commanded, end, steps)


def peak(x: np.ndarray, end: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
    """Per row, the largest ``|x|`` over its first ``end`` samples, refined by the parabola through
    the largest sample and its neighbours when it is a strict local maximum (a sampled oscillation's
    peak lies between samples: at 8 samples per period the largest sample alone can be
    1 - cos(pi/8) = 7.6 % low; a plateau, a clipped signal, is not refined). ``bound`` (per row)
    caps the refinement: a value the signal cannot exceed (the motor's torque limit)."""
    S = x.shape[1]
    a = np.abs(np.where(np.arange(S)[None, :] < end[:, None], x, np.nan))
    a = np.where(np.isnan(a), -np.inf, a)
    i = np.argmax(a, axis=1)
    rows = np.arange(x.shape[0])
    y1 = a[rows, i]
    y0 = a[rows, np.maximum(i - 1, 0)]
    y2 = a[rows, np.minimum(i + 1, S - 1)]
    strict = (i > 0) & (i < end - 1) & (y1 > y0) & (y1 > y2) & np.isfinite(y0) & np.isfinite(y2)
    den = np.where(strict, y0 - 2 * y1 + y2, -1.0)
    d = np.where(strict, 0.5 * (y0 - y2) / den, 0.0)
    refined = np.where(strict, y1 - 0.25 * (y0 - y2) * d, y1)
    if bound is not None:
        refined = np.minimum(refined, np.maximum(bound, y1))
    return np.where(np.isfinite(y1), refined, np.nan)


# --- metrics ---------------------------------------------------------------------------------------

def metrics(runs: Runs, refs: list, opt: TDOptions, at_times: list[float], torque_limit: np.ndarray,
            tau_reference: np.ndarray) -> dict[str, np.ndarray]:
    """The per-sample metrics of a chunk (:data:`METRICS` and the cone angle at each of ``at_times``)."""
    from .core.attitude import cone_angle
    from .core.fit import fit_mode
    from .simulate import SimOptions, _fit_start, fit_noise

    t = runs.t
    N, S = runs.omega_x.shape
    dt = float(t[1] - t[0])
    valid = np.arange(S)[None, :] < runs.end[:, None]
    cone = np.where(valid, np.degrees(cone_angle(runs.H_body)), np.nan)
    torque = np.where(valid, runs.torque, np.nan)
    out = {k: np.full(N, np.nan) for k in METRICS}
    out["peak_cone_angle_deg"] = peak(cone, runs.end)
    out["peak_motor_torque_n_m"] = peak(torque, runs.end, torque_limit)
    out["rms_motor_torque_n_m"] = np.sqrt(np.nanmean(torque ** 2, axis=1))
    over = np.abs(np.where(valid, runs.commanded, 0.0)) > torque_limit[:, None]
    out["saturation_time_s"] = over.sum(axis=1) * dt
    thr = (np.full(N, opt.settle_cone_deg) if opt.settle_cone_deg is not None
           else SETTLE_FRACTION * cone[:, 0])
    above = ~(cone < thr[:, None])                      # NaN (diverged) counts as above
    last = S - 1 - np.argmax(above[:, ::-1], axis=1)    # the last sample at or above the threshold
    out["settling_time_s"] = np.where(~above.any(axis=1), 0.0,
                                      np.where(last >= S - 1, np.inf, t[np.minimum(last + 1, S - 1)]))
    for at in at_times:
        col = np.full(N, np.nan)
        if at <= t[-1]:
            j = min(int(at // dt), S - 2)
            w = (at - t[j]) / dt
            col = (1 - w) * cone[:, j] + w * cone[:, j + 1]
        out[cone_column(at)] = col
    noise = fit_noise(SimOptions(model=opt.model, rtol=opt.rtol, atol=opt.atol))
    for i, ref in enumerate(refs):
        e = int(runs.end[i])
        root = ref.roots["nutation"]
        if e < 8 or not root.imag > 0:
            continue
        ti = t[:e]
        t0 = _fit_start(ref.all_roots, list(ref.roots.values()), float(ti[-1]))
        f = fit_mode(ti, runs.omega_x[i, :e], abs(root.imag), ref.others("nutation"), t0, noise=noise,
                     expected_rate=-root.real)
        if f.ok:
            out["tau_fit_s"][i] = f.tau
            out["tau_fit_error_s"][i] = f.tau_sigma
    with np.errstate(divide="ignore", invalid="ignore"):
        out["tau_fit_relative_difference"] = out["tau_fit_s"] / tau_reference - 1.0
    return out


# --- one chunk ---------------------------------------------------------------------------------------

# what a worker process imports to run a chunk: imported once, by the pool's fork server (ordered_map)
_WORKER_MODULES = ("dualspin.tdmc", "dualspin.simulate", "dualspin.results", "dualspin.core.solve",
                   "dualspin.params", "dualspin.core.nonlinear", "dualspin.core.fit", "dualspin.core.attitude",
                   "scipy.optimize")

def _td_chunk(design: Design, disps: list[Dispersion], seed: int, index: int, n: int, opt: TDOptions,
              at_times: tuple):
    """Chunk ``index``: draw, analyse (the results table, as the analysis Monte Carlo), simulate and
    measure; ``(values, columns, rejected)``."""
    from .core.solve import closed_loop_eigenvalues
    from .params import make_batch
    from .simulate import DEFAULT_MODE_AMPLITUDE, DEFAULT_NUTATION_RATE
    from .results import evaluate_batch

    values, rejected = draw(design, disps, seed, index, n, _check_td(design))
    n = len(next(iter(values.values())))
    keys = design_keys(design)
    analysis = {k: v for k, v in values.items() if k in keys}
    b = make_batch(design, analysis, n=n)
    pred = prediction_design(design, values)
    bp = b if pred is design else make_batch(pred, analysis, n=n)
    cols, _ = evaluate_batch(bp, True)      # the linear prediction: the results table (sweep.evaluate's)
    eig = closed_loop_eigenvalues(bp, passive=True)
    g = _si(design, values, n)
    wx0 = g("initial.nutation_rate", DEFAULT_NUTATION_RATE)
    q0 = g("initial.mode_amplitude", DEFAULT_MODE_AMPLITUDE) if design.vehicle.flex_modes else np.zeros(n)
    motors = _hardware(design, values, n, "motor")
    sensors = _hardware(design, values, n, "sensor")
    period = 0.0
    if sensors is not None and opt.model == "nonlinear":
        periods = {s.sample_time for s in sensors}
        if len(periods) > 1:
            raise ConfigError("the sensor's sample time may not be dispersed (the samples of a chunk share "
                              "one output grid)", "sensor.sample_time")
        period = periods.pop()
    t, every = output_grid(cols, values, design, opt, n, period)
    if opt.model == "linear":
        runs = simulate_linear(b, t, wx0, q0, g("vehicle.Izz_rotor"))
    else:
        runs = simulate_nonlinear(design, b, values, t, every, opt, wx0, q0, motors, sensors,
                                  [design.sensor.seed if design.sensor else 0, seed, index])
    limit = np.array([m.torque_limit for m in motors]) if motors is not None else np.full(n, np.inf)
    refs = _references(cols, eig, len(design.vehicle.flex_modes), opt.model)
    td = metrics(runs, refs, opt, list(at_times), limit, np.asarray(cols["nutation.tau_net_exact_s"], float))
    td["integrator_steps"] = np.asarray(runs.steps, np.int64)
    td["completed"] = runs.end == t.size
    return values, {**cols, **td}, rejected


# --- the run ---------------------------------------------------------------------------------------

class _WorstBy:
    """The :data:`N_WORST` samples of largest ``badness`` across chunks (ties: the lower index)."""

    def __init__(self):
        self.rows: list[tuple] = []

    def feed(self, offset: int, bad: np.ndarray, row) -> None:
        for i in np.argsort(-bad, kind="stable")[:N_WORST]:
            self.rows.append((-float(bad[i]), offset + int(i), row(int(i))))
        self.rows = sorted(self.rows, key=lambda r: (r[0], r[1]))[:N_WORST]


@dataclass
class TDResult:
    """A time-domain Monte Carlo: the analysis Monte Carlo's summary plus the simulations'."""

    base: object                     # montecarlo.MonteCarloResult of the same samples
    options: TDOptions
    requirements: list
    p_fail: dict
    failed: dict
    worst_samples: dict
    fit_failures: int
    not_settled: int
    incomplete: int
    steps: int
    median_tau_fit_s: float | None = None
    median_tau_exact_s: float | None = None
    wall_time_s: float | None = None
    extra: dict = field(default_factory=dict)
    hardware_note: str = ""          # what of the motor and sensor the linear prediction includes

    def to_dict(self) -> dict:
        out = self.base.to_dict()
        rel = (self.median_tau_fit_s / self.median_tau_exact_s - 1.0
               if self.median_tau_fit_s is not None and self.median_tau_exact_s else None)
        out.update({
            "simulate": self.options.to_dict(),
            "requirements": [dict(r.to_dict(), failed=self.failed[r.text], p_fail=self.p_fail[r.text])
                             for r in self.requirements],
            "p_fail": dict(self.p_fail),
            "worst_samples": self.worst_samples,
            "fit_failures": self.fit_failures,
            "not_settled": self.not_settled,
            "incomplete_runs": self.incomplete,
            "integrator_steps": self.steps,
            "median_tau_fit_s": self.median_tau_fit_s,
            "median_tau_net_exact_s": self.median_tau_exact_s,
            "median_tau_relative_difference": rel,
            "reference": "nutation.tau_net_exact_s: the exact net root of the linear model (loop, passive, "
                         "structural and damper damping" + self.hardware_note + ") of the same sample",
        })
        return out


def prediction_design(design: Design, values: dict | None = None) -> Design:
    """The design whose linear analysis predicts each run: the loop with the motor lag and the
    sensor's hold (:func:`dualspin.hardware.linear_equivalent`, as simulate's reference), unless a
    controller, ``motor.time_constant`` or ``sensor.sample_time`` key is dispersed (``values``):
    then the ideal loop's (``reference`` of the JSON says which)."""
    from dataclasses import replace

    from .hardware import linear_equivalent

    keys = values or {}
    if any(k.startswith("controller.") or k in ("motor.time_constant", "sensor.sample_time") for k in keys):
        return design
    c, added = linear_equivalent(design.controller, design.motor, design.sensor)
    return replace(design, controller=c) if added else design


def run(design: Design, disps: list[Dispersion], samples: int, seed: int, opt: TDOptions,
        requirements: list[Requirement] = (), chunk: int = TD_CHUNK, workers: int | None = None,
        client=None, progress=None, sink=None) -> TDResult:
    """Draw ``samples`` designs, analyse and simulate each, and summarise (module docstring).

    ``sink(i0, values, columns)`` receives every chunk's per-sample rows in sample order, as
    :func:`dualspin.montecarlo.run`'s."""
    opt.validate()
    check_dispersions(disps, samples)
    v = design.vehicle
    if not v.has_nutation:
        raise ConfigError("the time-domain Monte Carlo fits the nutation: it needs a dual-spin vehicle",
                          "--simulate")
    if design.controller.sampling is not None:
        raise ConfigError("the time-domain Monte Carlo does not simulate a digital controller "
                          "(controller.sample_time) yet; use dualspin simulate for one run", "--simulate")
    if opt.model == "linear" and any(d.on_rotor for d in v.dampers):
        raise ConfigError("a damper on the rotor makes the linear model periodic (a Floquet problem, not a "
                          "matrix exponential): use --simulate nonlinear", "--simulate")
    if opt.model == "linear":
        for d in disps:
            if d.key.startswith(("motor.", "sensor.")):
                raise ConfigError("the linear model has an ideal motor and sensor: dispersing them needs "
                                  "--simulate nonlinear", d.key)
    at_times = tuple(sorted({r.at for r in requirements if r.at is not None}))
    for r in requirements:
        if r.at is not None and r.at > opt.duration:
            raise ConfigError(f"--require {shorten(r.text)}: {r.at:g} s is after the end of the run "
                              f"({opt.duration:g} s)", "--require")
    if opt.model == "nonlinear" and client is None and (workers or 2) > 1 and samples > chunk:
        _compile_once(design)
    tasks = ((design, disps, seed, i, min(chunk, samples - i * chunk), opt, at_times)
             for i in range((samples + chunk - 1) // chunk))
    results = ordered_map(_td_chunk, tasks, workers, client, progress, size=lambda t: t[4], processes=True,
                          preload=_WORKER_MODULES)
    summary = Summary(True, METRICS)
    failed = {r.text: 0 for r in requirements}
    worst = {r.text: _WorstBy() for r in requirements}
    if not requirements:
        worst["tau_fit_s"] = _WorstBy()
    fit_failures = not_settled = incomplete = steps = 0
    from .montecarlo import Percentiles

    med_fit, med_exact = Percentiles(), Percentiles()
    for values, cols, rej in results:
        i0 = summary.n
        if sink is not None:
            sink(i0, values, cols)
        summary.feed(values, cols, rej)
        fit_failures += int(np.isnan(cols["tau_fit_s"]).sum())
        not_settled += int(np.isinf(cols["settling_time_s"]).sum())
        incomplete += int((~cols["completed"]).sum())
        steps += int(cols["integrator_steps"].sum())
        med_fit.feed(cols["tau_fit_s"])
        med_exact.feed(cols["nutation.tau_net_exact_s"])
        shown = [k for k in METRICS if k != "tau_fit_relative_difference"]

        def row(i, extra=()):
            return {**{k: _num(cols[k][i]) for k in shown}, **{k: _num(cols[k][i]) for k in extra},
                    **{k: _num(cols[k][i]) for k in PREDICTION if k in cols},
                    **{k: float(v[i]) for k, v in values.items()}}
        for r in requirements:
            f = r.failed(cols)
            failed[r.text] += int(f.sum())
            extra = (r.column,) if r.column not in shown else ()
            worst[r.text].feed(i0, r.badness(cols), lambda i, e=extra: row(i, e))
        if not requirements:
            with np.errstate(divide="ignore"):
                bad = np.where(np.isnan(cols["tau_fit_s"]), np.inf, -1.0 / cols["tau_fit_s"])
            worst["tau_fit_s"].feed(i0, bad, row)
    base = summary.result(seed, chunk, disps)
    n = base.samples
    p_fail = {k: c / n for k, c in failed.items()}
    worst_out = {k: [{"index": i, **r} for _, i, r in w.rows] for k, w in worst.items()}
    from .hardware import linear_equivalent

    added = linear_equivalent(design.controller, design.motor, design.sensor)[1]
    pred = prediction_design(design, {d.key: None for d in disps})
    note = ("" if not added else f"; with {' and '.join(added)}" if pred is not design else
            "; the ideal loop: a dispersed controller, motor lag or sensor sample time leaves the motor lag and "
            "the sensor's hold out")
    return TDResult(base, opt, list(requirements), p_fail, failed, worst_out, fit_failures, not_settled,
                    incomplete, steps, med_fit.get(50), med_exact.get(50), hardware_note=note)


def _compile_once(design: Design) -> None:
    """Compile the batch integrator here, before the worker processes start, when numba's cache does not
    hold it (a fresh install, a changed source): the workers then load it instead of each compiling
    it at once. A two-sample run of the design itself."""
    from .core import nonlinear as nl
    from .params import make_batch

    if nl.is_cached(batch=True):
        return
    b = make_batch(design, {}, n=2)
    Y0, params = initial_state(design, b, {}, np.full(2, 1e-3), np.zeros(2))
    nl.integrate_batch(Y0, np.array([0.0, 0.01]), params, 1e-6, 1e-9, 1e-3, 1000)


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None
