"""The model of the rig: parameters, nonlinear Furuta dynamics, and (in `furuta.linear`) the linearisation.

One home for the physics that the simulated driver, the controller design and the analysis tools
share. Importing `furuta` imports no numpy: the sim integrates the plant in plain floats for speed;
only `furuta.linear` needs numpy. It imports nothing from `hal` or `rip_daemon`.
"""

from furuta.dynamics import FurutaDynamics, LinearDynamics, rk4_step
from furuta.parameters import FurutaParameters

__all__ = ["FurutaDynamics", "FurutaParameters", "LinearDynamics", "rk4_step"]
