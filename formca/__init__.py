"""formca — formation-based collision avoidance for groups of autonomous vehicles.

Thin command-line package; the work is done by the ``planner`` and ``executor`` packages.
"""

__version__ = "0.1.0"
