"""Figures (matplotlib, Agg backend; shell side).  ``common`` holds the shared map helpers."""
