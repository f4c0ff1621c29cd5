"""The shell: settings, command line, and the ground-station daemon."""
