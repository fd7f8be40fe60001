"""The built-in software-in-the-loop vehicle: a MAVLink autopilot emulator (PX4 and ArduPilot flavours) in front of
a physics model (6-DOF quad, the chapter's planar PVTOL, JSBSim's F450), with its own clock and fault injection.

It shares no code with the offboard service: a controller talks to it only over MAVLink.
"""

from sitl.runner import Sitl, SitlConfig

__all__ = ["Sitl", "SitlConfig"]
