"""gcs_planner.link"""
