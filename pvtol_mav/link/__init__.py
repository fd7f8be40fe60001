"""Layer 2: the MAVLink link (async pymavlink, MAVSDK) and the autopilot dialects (PX4, ArduPilot)."""
