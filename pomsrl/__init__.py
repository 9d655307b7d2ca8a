"""pomsrl: safe reinforcement learning guided by past-time STL online monitoring.

The distribution's shared pieces live here: the root exception and the command line.
The work itself is done by the packages ``cosim`` (FMU co-simulation), ``monitor``
(pSTL robustness) and ``agents`` (environment and DDPG family).
"""

from pomsrl.errors import PomsrlError

__version__ = "0.1.0"
__all__ = ["PomsrlError", "__version__"]
