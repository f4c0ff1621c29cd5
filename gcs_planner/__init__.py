"""gcs-planner: a MAVLink path service for small unmanned aircraft among tall buildings.

Core (pure, no I/O beyond ``maps.load_map``): ``units → frames → maps → planning → trajectory →
mission``.  Shell: ``link`` (MAVLink transports and protocol clients) and ``service`` (CLI, daemon).
"""

__version__ = "0.1.0"
