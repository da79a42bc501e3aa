"""Compiled plant (motors, RK4, ground contact, exogenous inputs) and the fused lockstep loop.

The plain-Python plant (``sitl.plant``, ``sitl.dynamics``, ``sitl.motors``) is the reference;
the kernels here repeat it operation for operation on float64 arrays (numba, no fastmath).
"""

from pathlib import Path as _Path

from flightcore.fast import drop_stale_cache as _drop
from flightcore.fast import here as _here

# The compiled loop and plant steps inline the kernels of flightcore.fast and of layout/plant.
_DIR = _Path(__file__).parent
_drop("sitl", _here("__init__", "layout", "kernels", "estlayout", "estimator")
      + [str(_DIR / f"{n}.py") for n in ("layout", "plant")],
      [str(_DIR / f"{n}.py") for n in ("plant", "loop", "realtime")])
# The sensed loop also inlines the estimator, the sensor rig and the plain loop's helpers.
_drop("sitl-sensed", _here("__init__", "layout", "kernels", "estlayout", "estimator")
      + [str(_DIR / f"{n}.py") for n in ("layout", "plant", "loop", "senslayout", "sensors")],
      [str(_DIR / f"{n}.py") for n in ("sensors", "sensed")])
