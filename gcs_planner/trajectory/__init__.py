"""gcs_planner.trajectory"""
