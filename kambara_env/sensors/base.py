"""The common part of every sensor: config keys, corruption parameters and the
measurement model the estimator uses (h, Jacobians, linearisation, R).

Keys every sensor accepts (``{u}`` is the unit suffix of the output group: ``_deg`` for
angles, ``_deg_s`` for angular rates, nothing for SI; MotionPak prefixes ``gyro_`` and
``accel_``). Vector keys take a scalar (all components) or one value per component.

==========================  =============================================================
``type``                    sensor type (``depth``, ``accelerometer``, ``tcm2``, ...)
``enabled``                 false drops the sensor from the suite
``rate_hz``                 sampling rate on the simulation clock (0 < rate <= 1000 Hz)
``latency_s``               delay from measurement to delivery (0 <= latency <= 10 s)
``noise_std{u}``            white noise standard deviation
``bias{u}``                 constant bias
``bias_walk{u}``            drift: random-walk density [unit/sqrt(s)]
``bias_tau_s``              drift correlation time; null = pure random walk, else
                            first-order Gauss-Markov with stationary std walk*sqrt(tau/2)
``bias_limit{u}``           clip the drift to +-limit (0 = unbounded)
``range{u}``                [min, max] (digital sensors; analog ones derive it)
``resolution{u}``           quantisation step (digital sensors; analog ones: A/D LSB)
``dropout_prob``            probability a sample is lost (valid False, value NaN)
``dropout_start_s``,        the dropout window [start, end): ``dropout_prob`` acts only
``dropout_end_s``           inside it (default: the whole episode); a burst: prob 1
``spike_prob``              probability of an outlier: +-``spike_magnitude{u}`` added
``spike_start_s``,          the spike window (default: the whole episode)
``spike_end_s``
``stuck_time_s``            from this time the output is stuck ...
``stuck_end_s``             ... until this time (default: null, to the end) ...
``stuck_value{u}``          ... at this value, or (null) at the last good value
``bias_step_time_s``        from this time ``bias_step{u}`` is added ...
``bias_step_end_s``         ... until this time (default: null, to the end)
``invalid_start_s``,        every sample in [start, end) is invalid (valid False, NaN),
``invalid_end_s``           as when the TCM2 reports its magnetometer field out of range
                            (default: no window; end null = to the end of the episode)
``filter_model``            what the filter believes: ``noise_scale`` (x noise_std in R),
                            ``bias{u}`` (default: the plant's constant bias)
==========================  =============================================================

A fault window is [start, end) in seconds of simulation time, compared with each sample's
measurement time n / rate_hz; the end must be after the start. The spike and dropout
windows only gate the effect: a sensor with ``spike_prob`` or ``dropout_prob`` > 0 reads
its uniform for every sample, in or out of the window (and the spike signs for the spikes
it adds), so what the stream holds at each sample depends on the time and the config only,
never on the state or the actions (which is what pairs episodes by seed).
"""

from __future__ import annotations

import math

import numpy as np

from kambara_env.sensors import _kernels as K
from kambara_env.sensors import model_kernels as MK
from kambara_env.sensors._reader import UNIT_FACTORS, Reader
from kambara_env.vehicle.dynamics import STATE_NAMES, check_state, check_thrust

MAX_RATE_HZ = 1000.0
"""Upper bound of ``rate_hz`` (the thesis' fastest sensor samples at 200 Hz); the suite
samples every tick of every control step, so the bound also bounds the work per step."""
MAX_LATENCY_S = 10.0
"""Upper bound of ``latency_s``: the latency queue holds ``rate_hz * latency_s`` samples."""


FAULT_WINDOWS = (
    # start key, end key, start slot, end slot, default window: the whole episode (True)
    # or none (False: the window exists only when its start key is set)
    ("dropout_start_s", "dropout_end_s", K.L_DROP_T0, K.L_DROP_T1, True),
    ("spike_start_s", "spike_end_s", K.L_SPIKE_T0, K.L_SPIKE_T1, True),
    ("stuck_time_s", "stuck_end_s", K.L_STUCK_T, K.L_STUCK_END, False),
    ("bias_step_time_s", "bias_step_end_s", K.L_BSTEP_T, K.L_BSTEP_END, False),
    ("invalid_start_s", "invalid_end_s", K.L_INV_T0, K.L_INV_T1, False),
)
"""The fault window keys and their slots in the kernel's per-sensor row (``K.L_*``)."""


def _window(r: Reader, start_key: str, end_key: str, always: bool) -> tuple[float, float]:
    """(start, end) [s] of one fault window from its two keys (null: the default)."""
    start = r.number(start_key, None, lo=0.0, allow_none=True)
    end = r.number(end_key, None, lo=0.0, allow_none=True)
    if start is None and not always:
        if end is not None:
            raise r.error(end_key, end, f"null unless '{start_key}' is set (the end of "
                          "its window)")
        return math.inf, math.inf
    lo = 0.0 if start is None else start
    if end is not None and end <= lo:
        raise r.error(end_key, end, f"a time after '{start_key}' = {lo!r} s (the window "
                      "is [start, end))")
    return lo, math.inf if end is None else end


class Sensor:
    """One instrument. Subclasses set the class attributes and ``_specific``."""

    TYPE = ""
    CODE = -1
    OUTPUT_NAMES: tuple[str, ...] = ()
    GROUPS: tuple[tuple[str, str, int, int], ...] = ()   # (prefix, unit suffix, start, stop)
    ANGLES: tuple[int, ...] = ()
    OBSERVES: tuple[str, ...] = ()
    DIGITAL = True
    RATE_RANGE: tuple[float, float] | None = None
    DEFAULTS: dict = {}

    def __init__(self, name: str, cfg: dict, source: str, kernel_constants: np.ndarray):
        self.name = name
        self.source = source
        self._c = kernel_constants
        r = Reader(cfg, source, name)
        D = self.DEFAULTS
        r.raw("type", None)
        self.enabled = r.flag("enabled", True)
        self.rate_hz = r.number("rate_hz", D["rate_hz"], positive=True, hi=MAX_RATE_HZ)
        if self.RATE_RANGE and not self.RATE_RANGE[0] <= self.rate_hz <= self.RATE_RANGE[1]:
            raise r.error("rate_hz", cfg.get("rate_hz"),
                          f"a rate in [{self.RATE_RANGE[0]}, {self.RATE_RANGE[1]}] Hz "
                          f"({self.TYPE} datasheet)")
        self.latency_s = r.number("latency_s", D.get("latency_s", 0.0), lo=0.0,
                                  hi=MAX_LATENCY_S)
        tau = r.number("bias_tau_s", D.get("bias_tau_s"), positive=True, allow_none=True)
        self.dim = m = len(self.OUTPUT_NAMES)
        comp = np.zeros((K.N_COMP, K.MAX_DIM))
        comp[K.C_LO] = -np.inf
        comp[K.C_HI] = np.inf
        comp[K.C_LP] = 1.0
        comp[K.C_ANGLE, list(self.ANGLES)] = 1.0
        lvl = np.zeros(K.N_LVL)
        lvl[K.L_RATE] = self.rate_hz
        lvl[K.L_LATENCY] = self.latency_s
        lvl[K.L_DROP_P] = r.probability("dropout_prob", D.get("dropout_prob", 0.0))
        lvl[K.L_SPIKE_P] = r.probability("spike_prob", D.get("spike_prob", 0.0))
        for start, end, i0, i1, always in FAULT_WINDOWS:
            lvl[i0], lvl[i1] = _window(r, start, end, always)
        walk = np.zeros(K.MAX_DIM)
        stuck_has = True
        fm_cfg = r.raw("filter_model", {})
        fm = Reader(fm_cfg if fm_cfg is not None else {}, source, f"{name}.filter_model")
        self.filter_noise_scale = fm.number("noise_scale", 1.0, lo=0.0)
        self.filter_bias = np.zeros(m)
        for prefix, suffix, a, b in self.GROUPS:
            f, n = UNIT_FACTORS[suffix], b - a

            def key(base, prefix=prefix, suffix=suffix):
                return f"{prefix}{base}{suffix}"

            def vec(base, default=0.0, nonneg=False, allow_none=False, k=key, n=n, f=f):
                return r.vector(k(base), n, D.get(k(base), default), f, nonneg=nonneg,
                                allow_none=allow_none)

            comp[K.C_NOISE, a:b] = vec("noise_std", nonneg=True)
            comp[K.C_BIAS, a:b] = vec("bias")
            walk[a:b] = vec("bias_walk", nonneg=True)
            comp[K.C_LIMIT, a:b] = vec("bias_limit", nonneg=True)
            comp[K.C_SPIKE, a:b] = vec("spike_magnitude", nonneg=True)
            comp[K.C_BSTEP, a:b] = vec("bias_step")
            stuck = vec("stuck_value", None, allow_none=True)
            if stuck is None:
                stuck_has = False
            else:
                comp[K.C_STUCK, a:b] = stuck
            if self.DIGITAL:
                rng = r.ranges(key("range"), n, D[key("range")], f)
                comp[K.C_LO, a:b], comp[K.C_HI, a:b] = rng[:, 0], rng[:, 1]
                comp[K.C_Q, a:b] = vec("resolution", nonneg=True)
            fb = fm.vector(key("bias"), n, None, f, allow_none=True)
            self.filter_bias[a:b] = comp[K.C_BIAS, a:b] if fb is None else fb
        lvl[K.L_STUCK_HAS] = 1.0 if stuck_has else 0.0
        self.sp = np.zeros(K.N_SP)
        self.comp, self.lvl = comp, lvl
        self._specific(r)
        r.finish()
        fm.finish()
        # drift per sample: b <- a b + q w
        h = 1.0 / self.rate_hz
        if tau is None:
            lvl[K.L_DRIFT_A] = 1.0
            comp[K.C_DRIFT_Q] = walk * math.sqrt(h)
        else:
            a_ = math.exp(-h / tau)
            lvl[K.L_DRIFT_A] = a_
            comp[K.C_DRIFT_Q] = walk * math.sqrt(0.5 * tau * (1.0 - a_ * a_))
        self.bias_tau_s = tau
        self.bias_walk = walk[:m].copy()
        """Drift density per output [unit/sqrt(s)] (random walk, or Gauss-Markov with
        ``bias_tau_s``): what a filter that estimates the bias needs."""

    def _specific(self, r: Reader) -> None:
        """Read the type's own keys; fill ``self.sp`` (and range/quantisation if analog)."""

    # ---- the noise-free model (same kernel that generates the data) ------------------
    def true_reading(self, state, deriv, thrust) -> tuple[np.ndarray, bool]:
        """Ideal reading from a state and its time derivative (no bias, no noise, no
        saturation), and the instrument's own validity (TCM2 field range)."""
        out = np.empty(K.MAX_DIM)
        ok = K.true_value(self.CODE, self.sp, np.asarray(state, float),
                          np.asarray(deriv, float), np.asarray(thrust, float), out)
        return out[: self.dim].copy(), bool(ok)

    def h(self, state, thrust) -> np.ndarray:
        """Expected reading as the filter models it: the true reading (accelerations from
        the dynamics with the suite's vehicle constants) plus the filter's believed bias;
        angles wrapped to [-pi, pi). No saturation or quantisation
        (:func:`~kambara_env.sensors.model_kernels.measurement`)."""
        s, u = check_state(state), check_thrust(thrust)
        out = np.empty(K.MAX_DIM)
        MK.measurement(self.CODE, self.sp, self._fbias, self._angle_mask, self.dim, s, u,
                       self._c, np.empty(MK.N_WORK), out)
        return out[: self.dim].copy()

    @property
    def _angle_mask(self) -> np.ndarray:
        mask = np.zeros(K.MAX_DIM, np.int64)
        mask[list(self.ANGLES)] = 1
        return mask

    @property
    def _fbias(self) -> np.ndarray:
        out = np.zeros(K.MAX_DIM)
        out[: self.dim] = self.filter_bias
        return out

    def _diff(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        out = a - b
        for j in self.ANGLES:
            out[j] = K.wrap_angle(out[j])
        return out

    def jacobian_fd(self, state, thrust, eps: float = MK.FD_EPS
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Central finite differences of :meth:`h`: (H (dim, 12), D (dim, 5))
        (:func:`~kambara_env.sensors.model_kernels.jacobian_fd`)."""
        s, u = check_state(state), check_thrust(thrust)
        H = np.empty((self.dim, 12))
        D = np.empty((self.dim, 5))
        MK.jacobian_fd(self.CODE, self.sp, self._fbias, self._angle_mask, self.dim, s, u,
                       self._c, float(eps), H, D, np.empty(MK.N_WORK), True)
        return H, D

    def _analytic(self, s: np.ndarray, u: np.ndarray):
        """Analytic (dh/ds (dim, 12), dh/du (dim, 5)) where the reading has them, else
        None (:func:`~kambara_env.sensors.model_kernels.analytic_jacobian`)."""
        H, D = np.zeros((self.dim, 12)), np.zeros((self.dim, 5))
        ok = MK.analytic_jacobian(self.CODE, self.sp, s, u, self._c, np.empty(MK.N_JWORK),
                                  H, D)
        return (H, D) if ok else None

    def jacobian(self, state, thrust) -> np.ndarray:
        """dh/ds (dim, 12): analytic where available, else central differences."""
        s, u = check_state(state), check_thrust(thrust)
        HD = self._analytic(s, u)
        return self.jacobian_fd(s, u)[0] if HD is None else HD[0]

    def jacobian_thrust(self, state, thrust) -> np.ndarray:
        """dh/du (dim, 5)."""
        s, u = check_state(state), check_thrust(thrust)
        HD = self._analytic(s, u)
        return self.jacobian_fd(s, u)[1] if HD is None else HD[1]

    def linearize(self, state0, thrust0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(H, D, z0) with h(s, u) ~= z0 + H (s - s0) + D (u - u0)."""
        s, u = check_state(state0), check_thrust(thrust0)
        HD = self._analytic(s, u)
        H, D = self.jacobian_fd(s, u) if HD is None else HD
        return H, D, self.h(s, u)

    @property
    def R(self) -> np.ndarray:
        """Noise covariance the filter believes: (filter noise_scale x noise_std)^2 plus
        the quantisation noise LSB^2/12. Drift and faults are not in R."""
        q = self.comp[K.C_Q, :self.dim]
        return np.diag(self.noise_var + q**2 / 12.0)

    @property
    def noise_var(self) -> np.ndarray:
        """The believed white-noise variance per output, (filter noise_scale x
        noise_std)^2: R's diagonal without the quantisation (what the interval model of
        :mod:`estimators.quantised` reads a quantised output with)."""
        return (self.filter_noise_scale * self.comp[K.C_NOISE, :self.dim]) ** 2

    @property
    def noise_std(self) -> np.ndarray:
        """Plant white-noise std per output (SI), before the suite's noise_scale."""
        return self.comp[K.C_NOISE, : self.dim].copy()

    @property
    def resolution(self) -> np.ndarray:
        """Quantisation step per output (SI); 0 = none."""
        return self.comp[K.C_Q, : self.dim].copy()

    @property
    def output_range(self) -> np.ndarray:
        """(dim, 2) saturation limits (SI)."""
        return np.stack([self.comp[K.C_LO, : self.dim], self.comp[K.C_HI, : self.dim]], 1)

    @property
    def observes(self) -> tuple[str, ...]:
        """Names of the state components h depends on directly."""
        return self.OBSERVES

    @property
    def observes_idx(self) -> tuple[int, ...]:
        return tuple(STATE_NAMES.index(n) for n in self.OBSERVES)

    @property
    def angle_components(self) -> tuple[int, ...]:
        """Output indices that are angles (wrap innovations to [-pi, pi))."""
        return self.ANGLES

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, rate_hz={self.rate_hz})"
