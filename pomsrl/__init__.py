"""pomsrl: safe reinforcement learning guided by past-time STL online monitoring.

One import root, five layers that import only downward (DESIGN.md, "Packages and layers"):

1. bottom: :mod:`pomsrl.errors`, :mod:`pomsrl.paths`, :mod:`pomsrl.fmi`, :mod:`pomsrl.transport`;
2. engines, each usable alone: :mod:`pomsrl.fmus` (our FMUs and their builder),
   :mod:`pomsrl.cosim` (the co-simulation master), :mod:`pomsrl.monitor` (pSTL robustness),
   :mod:`pomsrl.agents` (the DDPG family);
3. tasks: :mod:`pomsrl.tasks` (any scenario and spec as a safe-RL environment, from a file);
4. the case study: :mod:`pomsrl.carfollowing`;
5. the application: :mod:`pomsrl.app` (command line, demo, experiments).
"""

from pomsrl.errors import PomsrlError

__version__ = "0.2.0"
__all__ = ["PomsrlError", "__version__"]
