"""Layer 3: offboard behaviour — the mapping from the laws to setpoints, the flight state machine, failsafes."""
