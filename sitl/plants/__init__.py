"""Physics models behind the SITL: a 6-DOF quad, the chapter's planar PVTOL, and JSBSim's F450."""
