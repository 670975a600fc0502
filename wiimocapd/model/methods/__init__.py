"""Pose methods, one module per family, each registered by name (``METHODS``).

``baselines`` (mean pose, ridge, kNN), ``xie2008`` (the paper), ``limbs`` (the limb networks,
the default) and ``network`` (the MLP code they share). A new method is one new module whose
class derives from :class:`~wiimocapd.model.methods.base.PoseMethod` and is decorated with
:func:`~wiimocapd.model.methods.base.register_method`; import it here so it registers.
"""

from wiimocapd.model.methods import limbs, xie2008, baselines  # noqa: F401  (they register)
from wiimocapd.model.methods.base import METHODS, PoseMethod, register_method

DEFAULT_METHOD = "limbheads"

__all__ = ["DEFAULT_METHOD", "METHODS", "PoseMethod", "register_method"]
