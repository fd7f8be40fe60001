"""The built-in SITL's defaults fly what the real SITLs fly: each flavour's quad on its real SITL's estimate
(ArduPilot: ArduCopter's EKF3 and its SITL's holding ground; PX4: SIH's GPS-grade EKF2), so that the service's
mission figures in the default built-in SITL are those measured on the real SITLs (docs/fidelity.md). The upper
bounds are issue 10's goal over the real SITL's figures across its boots (a factor 1.5 above the largest); the
lower bound on the lateral hover, half the real SITL's smallest, fails if the default were a motion-capture
estimate again (mm). The built-in's own figures vary from run to run with the GPS-grade estimate (PX4: lateral
4.7-7.1 cm, altitude 1.0-2.6 cm, take-off overshoot 2.6-6.3 cm over nine flights)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.offboard.harness import config, fly_once, sitl_for

LOCKSTEP = ("--lockstep", "--speedup", "0")
# the real SITLs' service figures over their boots (docs/fidelity.md): lateral / altitude hover RMS, take-off
# overshoot [m], 2 m step settling [s]
REAL: dict[str, dict[str, tuple[float, float]]] = {
    "ardupilot": {"lateral": (0.0081, 0.0168), "altitude": (0.0024, 0.0025), "takeoff": (0.042, 0.082),
                  "settling": (4.91, 4.98)},
    "px4": {"lateral": (0.056, 0.114), "altitude": (0.017, 0.022), "takeoff": (0.052, 0.086),
            "settling": (6.96, 12.0)},
}  # fmt: skip
# the service as the real-SITL tests fly it: on SIH, the velocities from the positions
SECTIONS: dict[str, dict[str, dict[str, Any]]] = {"ardupilot": {}, "px4": {"control": {"estimator": "filtered"}}}


FACTOR = 1.5


@pytest.mark.integration
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_default_built_in_flies_the_service_as_the_real_sitl(autopilot: str, tmp_path: Path) -> None:
    with sitl_for(autopilot, *LOCKSTEP) as url:
        r = fly_once(config(url, autopilot, **SECTIONS[autopilot]), log_dir=tmp_path)
    assert r.ok, r.reason
    real = REAL[autopilot]
    figures = {"lateral": r.hover_rms_lateral_m, "altitude": r.hover_rms_altitude_m,
               "takeoff": r.takeoff_overshoot_m, "settling": r.step_settling_time_s}  # fmt: skip
    assert all(figures[k] <= real[k][1] * FACTOR for k in real), figures
    assert figures["lateral"] >= real["lateral"][0] / 2, figures
