"""gcs_planner.planning"""
