"""``python -m sim``: run the point-mass SITL autopilot (see ``sim.cli``)."""

from sim.cli import main

raise SystemExit(main())
