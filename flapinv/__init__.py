"""flapinv: learned inverse-mapping control of flapping-wing micro air vehicles.

Data flow: dataset (``flapinv.data``, ``flapinv.sim``) → model → run directory →
export artifacts (``flapinv.export``) → firmware / controller → MAVLink bridge.
"""

__version__ = "0.1.0"
