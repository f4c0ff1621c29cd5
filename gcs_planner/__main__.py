"""``python -m gcs_planner`` — the same as the ``gcs-planner`` console script."""

from gcs_planner.service.cli import run

run()
