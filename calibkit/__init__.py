"""calibkit — guided industrial-robot calibration.

The public entry points are re-exported here; see ``docs/architecture.md``.
"""

from calibkit.core.errors import CalibkitError, CellError, DataError, ModelError
from calibkit.core.kinematics import KinematicModel, load_model

__version__ = "0.1.0"

__all__ = [
    "CalibkitError", "CellError", "DataError", "KinematicModel", "ModelError", "__version__",
    "load_model",
]
