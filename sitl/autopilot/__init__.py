"""Autopilot flavours of the SITL: PX4 and ArduPilot over a shared core."""
