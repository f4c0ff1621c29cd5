"""gcs_planner.maps"""
