"""The plant and the ocean current of ``kambara evaluate``, ``sweep`` and ``compare``.

``--plant thesis`` (the default) is the thesis' ground-frame model; ``--plant
hydrodynamic`` the Fossen-form truth the filters do not know (README: *Hydrodynamic
truth*). ``--current SPEED`` adds a constant ground-frame current towards
``--current-direction-deg`` (0 = +x, 90 = +y); only the hydrodynamic plant has one.
Every check raises ``ValueError`` naming the option, the value and what was expected,
before any job runs.
"""

from __future__ import annotations

import math

from kambara_env._config import is_real

PLANTS = ("thesis", "hydrodynamic")
MAX_CURRENT_MPS = 2.0
"""The largest current accepted [m/s]: strong tidal streams. Kambara's top speed on
the hydrodynamic plant is about 0.26 m/s (40 N of surge thrust against the linear and
quadratic damping), so every current above that carries it away."""


def check_plant(plant, where: str = "--plant") -> str:
    if not isinstance(plant, str) or plant not in PLANTS:
        raise ValueError(f"{where} {plant!r}; expected one of {list(PLANTS)}")
    return plant


def current_spec(speed, direction_deg=0.0, where: str = "--current") -> dict:
    """The env's ``current`` kwarg of a constant current of ``speed`` [m/s] towards
    ``direction_deg``; ``{}`` (no current) for speed 0 or None."""
    if speed is None:
        return {}
    if not (is_real(speed) and math.isfinite(speed) and 0.0 <= speed <= MAX_CURRENT_MPS):
        raise ValueError(f"{where} = {speed!r} m/s; expected a current speed in "
                         f"[0, {MAX_CURRENT_MPS}] m/s (the direction goes in "
                         "--current-direction-deg)")
    if not (is_real(direction_deg) and math.isfinite(direction_deg)
            and abs(direction_deg) <= 360.0):
        raise ValueError(f"--current-direction-deg = {direction_deg!r}; expected a direction "
                         "in [-360, 360] deg (0 = +x, 90 = +y)")
    if speed == 0.0:
        return {}
    return {"model": "constant", "speed": float(speed), "direction_deg": float(direction_deg)}


def plant_kwargs(plant: str = "thesis", speed=None, direction_deg=0.0) -> dict:
    """Env kwargs ``plant`` and ``current`` for the options; a current needs the
    hydrodynamic plant."""
    check_plant(plant)
    current = current_spec(speed, direction_deg)
    if current and plant != "hydrodynamic":
        raise ValueError(f"--current {speed} m/s needs --plant hydrodynamic (the thesis plant "
                         f"has no ocean current; --plant is {plant!r})")
    return {"plant": plant, "current": current}


def current_label(current: dict) -> str:
    """``none`` or ``0.25 m/s @ 45 deg`` (a table column)."""
    if not current or current.get("model", "none") == "none":
        return "none"
    return f"{current.get('speed', 0.0):g} m/s @ {current.get('direction_deg', 0.0):g} deg"


def plant_labels(env_kwargs: dict, always: bool = False) -> dict:
    """The ``plant`` and ``current`` columns of a job's result rows; none for the thesis
    plant unless ``always`` (a run comparing plants), so that its tables stay as they
    were before the hydrodynamic plant existed."""
    plant = env_kwargs.get("plant", "thesis")
    if plant == "thesis" and not always:
        return {}
    return {"plant": plant, "current": current_label(env_kwargs.get("current") or {})}
