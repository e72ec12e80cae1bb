"""mecanum-hil: the unified feedback-linearizing controller of a Mecanum robot, its CAN stack
(ODrive CAN Simple) and the simulated drives and robot it runs against.

The installed package. In the repository its parts stay in their own folders, linked here:
``mecanum`` (what both ends of the bus share), ``controller`` (the law and the node on the bus),
``firmware_sim`` (the simulated drives and robot), ``deploy`` (the command line, runners,
recording and tools) and ``config`` (the shipped scenarios and the DBC). The controller and the
firmware simulator never import each other.
"""

from mecanum_hil.mecanum import __version__

__all__ = ["__version__"]
