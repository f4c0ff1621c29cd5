"""gcs_planner.replay — recorded-log reading and analysis (the shell, not the core).

``logread`` reads telemetry logs (tlog, DataFlash ``.bin``, ULog) into a
:class:`~gcs_planner.replay.log_report.LogReport` (``logread_onboard`` for the on-board
formats); ``transfers`` reconstructs mission-protocol transfers from recorded messages;
``conformance`` compares a flown track with a plan directory (read through
:func:`gcs_planner.plan.read_bundle`).  The replay *transport* (feeding a log to the protocol
client) stays in :mod:`gcs_planner.link.replay`.
"""
