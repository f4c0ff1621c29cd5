"""gcs_planner.mission"""
