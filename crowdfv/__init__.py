"""crowdfv: macroscopic crowd evacuation with hard congestion.

The model of Maury, Roudneff-Chupin and Santambrogio (M3AS 2010): a density
``rho <= rho_max`` transported by the projection of the desired velocity
``U = -speed grad D / |grad D|`` onto the admissible velocities,
``u = U - grad p``, ``p >= 0`` living on the packed zone.

>>> import crowdfv
>>> callable(crowdfv.simulate) and callable(crowdfv.load_scene)
True
"""

import logging
from importlib.metadata import PackageNotFoundError, version as _pkg_version

try:
    __version__ = _pkg_version("crowdfv")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

# the package logs (dt halvings, LCP fallbacks) only where the application configures logging
logging.getLogger(__name__).addHandler(logging.NullHandler())

from .scene import SceneError, load_scene, parse_scene  # noqa: E402
from .run import Result  # noqa: E402
from .simulation import Simulation, SolverError, simulate  # noqa: E402

__all__ = ["__version__", "load_scene", "parse_scene", "SceneError", "Simulation", "simulate", "Result",
           "SolverError"]
