"""The ground-station daemon behind ``gcs-planner serve``.

``settings`` (what it is configured with), ``store`` (SQLite: requests, results, uploads,
events), ``jobs`` / ``planwork`` (the planning process pool and what its workers run),
``flights`` (one upload job on one vehicle: the link layer's upload, pre-flight checks, start
flow and flight watch, over ``gcs_planner.link.fleet``'s shared links), ``core`` (the ``Daemon`` wiring
them: plan and upload jobs, automated upload, recovery), ``inbox`` (watched request folder),
``auth`` (bearer token), ``models`` (request bodies), ``app`` (the FastAPI routes),
``jsonlog`` (one JSON line per log event).
"""
