"""The health monitor's settings (``estimator_config["health"]``,
:class:`HealthSettings`) and the silence limit each sensor gets from them
(:func:`silence_periods`). The monitor itself: :mod:`kambara_env.fusion.health`."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from kambara_env.sensors._kernels import L_DROP_P, L_DROP_T0, L_DROP_T1

HEALTH_KEY = "health"
"""The ``estimator_config`` key of the monitor's settings."""


@dataclass(frozen=True)
class HealthSettings:
    """The monitor's settings (``estimator_config["health"]``)."""

    window_s: float = 1.0
    """Length of the NIS window [s] (rounded to whole control steps, at least one)."""
    false_alarm: float = 1e-5
    """Two-sided false-alarm probability of each window test."""
    max_rejections: int = 25
    """Consecutive per-sample gate failures that flag a sensor on their own."""
    isolate: bool = True
    """Stop fusing a flagged sensor (False: flag only)."""
    lower_tail: bool = False
    """Also flag a window NIS below its lower quantile (two-sided test). Off by default:
    a quantised sensor at rest (the TCM2's 0.2 deg steps) reads nearly constant, so its
    NIS falls far below what its R predicts without any fault."""
    max_frozen_s: float | None = 1.5
    """Flag a sensor whose every output has stayed bit for bit the same for this long
    (a stuck output; None or 0: off). A stuck compass on a vehicle at rest leaves no
    mark on the NIS (the filter follows it, the truth drifts slowly), but a live
    sensor's noise and quantisation change its reading within a few samples."""
    max_silent_periods: float | None = 5.0
    """The longest silence (no valid sample) a sensor may have, in its sample periods
    (None or 0: no silence check). Each sensor's limit is the smaller of this and the
    silence its own design dropout rate makes as rare as ``false_alarm``
    (:func:`silence_periods`): a 1 Hz USBL that never drops a fix is flagged 1.5 s after
    its last one, a compass at the benchmark's 10 % dropout after 5 periods."""
    settle_s: float = 4.0
    """No flag in the first ``settle_s`` seconds after a reset: the filter's start-up is
    not consistent. On the thesis suite under PID the compass NIS is 10-18 per dof
    while the vehicle first accelerates into its heading turn (about 2 s; the ``kf`` is
    overconfident while manoeuvring, issue 11 section 3), and the accelerometer's a few
    per dof in the first second (initial estimate error); on StationKeeping with the
    positioning suite the compass window stays above its quantile until about 3.3 s.
    The counts and the window still run."""

    @classmethod
    def from_config(cls, value) -> HealthSettings:
        """From the ``health`` mapping (None: defaults); errors name the key, the value
        and what was expected."""
        if value is None:
            return cls()
        if not isinstance(value, dict):
            raise ValueError(f"estimator_config.health = {value!r}; expected a mapping "
                             f"with keys {[f.name for f in fields(cls)]}")
        bad = sorted(set(value) - {f.name for f in fields(cls)}, key=str)
        if bad:
            raise ValueError(f"estimator_config.health has unknown key(s) {bad}; valid: "
                             f"{[f.name for f in fields(cls)]}")
        out = cls(**value)
        out.check()
        return out

    def check(self) -> None:
        w, p, m = self.window_s, self.false_alarm, self.max_rejections
        if not (_real(w) and 0.0 < w <= 600.0):
            raise ValueError(f"estimator_config.health.window_s = {w!r}; expected a number "
                             "of seconds in (0, 600]")
        if not (_real(p) and 0.0 < p < 1.0):
            raise ValueError(f"estimator_config.health.false_alarm = {p!r}; expected a "
                             "probability in (0, 1)")
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise ValueError(f"estimator_config.health.max_rejections = {m!r}; expected an "
                             "integer >= 1")
        for name in ("isolate", "lower_tail"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"estimator_config.health.{name} = "
                                 f"{getattr(self, name)!r}; expected true or false")
        f = self.max_frozen_s
        if f is not None and not (_real(f) and 0.0 <= f <= 3600.0):
            raise ValueError(f"estimator_config.health.max_frozen_s = {f!r}; expected a "
                             "number of seconds in [0, 3600] or null (off)")
        q = self.max_silent_periods
        if q is not None and not (_real(q) and 0.0 <= q <= 1e6):
            raise ValueError(f"estimator_config.health.max_silent_periods = {q!r}; expected "
                             "a number of sample periods in [0, 1e6] or null (off)")
        if not (_real(self.settle_s) and 0.0 <= self.settle_s <= 3600.0):
            raise ValueError(f"estimator_config.health.settle_s = {self.settle_s!r}; "
                             "expected a number of seconds in [0, 3600]")


def _real(v) -> bool:
    return (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            and math.isfinite(float(v)))


def split_config(config: dict) -> tuple[dict, HealthSettings]:
    """``estimator_config`` without its ``health`` key, and the monitor's settings."""
    cfg = dict(config)
    return cfg, HealthSettings.from_config(cfg.pop(HEALTH_KEY, None))


def design_dropout(sensor) -> float:
    """The probability that ``sensor`` loses a sample by design: its ``dropout_prob``
    when that acts over the whole run (no ``dropout_start_s``/``dropout_end_s``); a
    windowed dropout is an injected fault, not the sensor's null behaviour (0)."""
    lvl = getattr(sensor, "lvl", None)
    if lvl is None:
        return 0.0
    always = lvl[L_DROP_T0] <= 0.0 and math.isinf(lvl[L_DROP_T1])
    return float(lvl[L_DROP_P]) if always else 0.0


def silence_periods(settings: HealthSettings, dropout: float) -> float:
    """A sensor's silence limit in sample periods (0: off). ``m`` lost samples in a row
    happen with probability ``dropout**m``; the smallest ``m >= 1`` with ``dropout**m <=
    false_alarm`` needs a silence of more than ``m`` periods (the gap between two valid
    samples is ``m + 1`` periods), so the limit is ``m + 0.5`` (half a period of slack
    for the sample phase), capped by ``max_silent_periods``."""
    cap = settings.max_silent_periods
    if not cap:
        return 0.0
    p = float(dropout)
    if not 0.0 <= p < 1.0:
        raise ValueError(f"dropout probability = {dropout!r}; expected a number in [0, 1)")
    m = 1 if p <= settings.false_alarm else math.ceil(
        math.log(settings.false_alarm) / math.log(p) - 1e-12)
    return min(float(cap), m + 0.5)
