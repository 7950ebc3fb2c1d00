"""``python -m toolkit.export.ros1_rig``: the simulated rig node, under the name ROS 1 exports give.

The README of every ROS 1 package ``toolkit export`` writes tells how to run it against the
simulated rig with ``python -m toolkit.export.ros1_rig``; the node itself is
:mod:`toolkit.sim.ros1_rig`. This module keeps that command working for exported packages.
"""

from __future__ import annotations

from toolkit.sim.ros1_rig import main

__all__ = ["main"]

if __name__ == "__main__":
    main()
