"""Pytest fixtures that start the SITL autopilot (``python -m sim``) on a free UDP port.

(Filled in by the SITL work; see ``sim/``.)
"""
