"""Point-mass SITL autopilot: a real process speaking MAVLink 2 over UDP on 127.0.0.1.

Run it::

    python -m sim --connect udpin:127.0.0.1:14550 --autopilot px4|ardupilot --vehicle plane|copter
                  [--home LAT,LON,ALT_M] [--speedup N] [--loss P] [--dup P] [--reorder P]
                  [--latency-ms N] [--seed N] [--tlog FILE] [--sysid N] ...

(``python -m sim --help`` lists the extras: per-direction faults ``--loss-in/--loss-out`` etc.,
``--drop-in-msg NAME[,NAME]`` (every GCS→sim packet of those message types is lost),
``--fence-action``, ``--reboot-at``, ``--cruise``, ``--turn-rate``, ``--heading-accel``,
``--control-port``, ``--max-wall-s``, ``--exit-with-parent``, ``--signing-key HEX`` (MAVLink 2
signing: everything sent is signed, unsigned input other than RADIO_STATUS is dropped).)

Connection topology
-------------------
The sim **listens**: ``--connect udpin:127.0.0.1:PORT`` (``PORT`` 0 = the OS picks a free one).
A ground station connects with ``udpout:127.0.0.1:PORT`` (pymavlink) or
``udpout://127.0.0.1:PORT`` (MAVSDK) and must send first — any message, normally its 1 Hz
HEARTBEAT — so the sim learns its address.  The sim answers every peer heard from in the last
30 s, so several ground stations (MAVProxy beside a test client) can share one vehicle.  The
reverse is possible too: ``--connect udpout:127.0.0.1:PORT`` makes the sim send to a GCS that
listens with ``udpin:127.0.0.1:PORT``.  On start the process prints one line
``SIM READY {json}`` with ``gcs_connection`` (the string a GCS should use), ``control``
(the control channel address) and ``pid``.

Identity: system id ``--sysid`` (default 1), component 1 (MAV_COMP_ID_AUTOPILOT1).  HEARTBEAT
autopilot 3 (ArduPilotMega) or 12 (PX4), type 1 (fixed wing) or 2 (quadrotor); custom modes as
:mod:`sim.modes` documents.

Clocks and determinism
----------------------
Flight advances in fixed steps of simulated time (0.02 s); ``--speedup N`` runs N simulated
seconds per wall second.  Telemetry rates, the offboard-loss rule (setpoints at ≥ 2 Hz of *sim*
time, so a streamer must send at ≥ 2·N Hz wall), loiter/delay times and tlog timestamps use sim
time.  Protocol timers that the peer also runs (mission transfer re-requests 1.5 s × 5, the
reboot silence, link latency) use wall time.  Link faults draw from seeded generators, one per
direction.  ``--lockstep-lead SIM_S`` couples the sim to its ground station: it advances at most
SIM_S simulated seconds past the last packet it received, then holds (HEARTBEAT once per wall
second only), so a GCS starved of CPU pauses the vehicle instead of falling behind it.  Tests
wait on the sim's clock: ``SimProcess.wait_until(pred, sim_s=..., what=...)``.

Python fixture
--------------
:class:`sim.testing.SimProcess` starts the process on a free port and cleans up after itself::

    with SimProcess("ardupilot", "plane", speedup=20, tlog=path) as sim:
        sim.gcs_connection            # "udpout:127.0.0.1:PORT"
        sim.mavsdk_connection         # "udpout://127.0.0.1:PORT"
        sim.fault("link", direction="both", loss=0.2)
        sim.fault("reboot", duration_s=2.0, keep_mission=None)   # None: per flavour
        sim.state()                   # dict: mode, armed, x_m, y_m, alt_rel_m, mission_current ...
        sim.wait_for(lambda s: s["mission_status"] == "complete", timeout_s=60)

The control channel is JSON over UDP on 127.0.0.1 (:mod:`sim.control`).  pytest fixtures
``sim_factory``, ``sim_ardupilot``, ``sim_px4`` live in ``tests/fixtures_sim.py``;
:class:`sim.gcs.MiniGcs` is a small pymavlink ground station with retries for quick checks.

Flavour differences worth knowing
---------------------------------
Each flavour stores missions and arms the way its firmware does; ``sim/CONFORMANCE.md`` lists
every rule with its source file in the firmware and the test that covers it.

- ArduPilot keeps home at mission seq 0 (downloads return the current home there, frame
  GLOBAL, AMSL) and starts missions at seq 1; PX4 has no home item.
- ArduPilot reads DO commands back with frame 0, location frames as their non-INT numbers
  (6 → 3), altitudes in whole centimetres, loiter radii in whole metres; it requests uploads with
  the legacy MISSION_REQUEST.  PX4 accepts DO items only in MAV_FRAME_MISSION, drops the takeoff
  pitch and refuses mission mode for a mission its feasibility check rejects (first waypoint
  beyond ``MIS_DIST_1WP`` = 900 m, takeoff not first, ...).
- ArduCopter does not arm in AUTO unless ``--auto-options 1`` (``AUTO_OPTIONS``); with
  ``--ekf-delay SIM_S`` it refuses to arm in GUIDED/LOITER/AUTO with "PreArm: Need Position
  Estimate" for that long after boot.  ArduPlane's RTL mission item switches the mode to RTL.
- Reboot fault: ArduPilot keeps the mission (EEPROM), PX4 comes back with it cleared
  (``--reboot-keeps-mission`` overrides).
- Entering PX4 OFFBOARD needs a setpoint in the last 0.5 s (sim); losing the stream fails safe
  to AUTO.LOITER (``COM_OBL_RC_ACT``).  ArduPilot GUIDED never fails safe; velocity setpoints
  expire after 3 s.

This package imports only ``gcs_planner.units`` and ``gcs_planner.frames``,
pymavlink, numpy and the standard library; ``gcs_planner`` never imports ``sim``.
"""
