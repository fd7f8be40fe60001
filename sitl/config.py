"""What a SITL run is made of: its configuration (validated when built), the flavour's default endpoints, and the
plant and autopilot it names."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import get_args

from sitl.autopilot.ardupilot import ArduPilotAutopilot
from sitl.autopilot.ardupilot_tuning import ardupilot_params
from sitl.autopilot.base import Autopilot
from sitl.autopilot.px4 import Px4Autopilot, px4_params
from sitl.autopilot.vocabulary import FlavourName, PlantName
from sitl.boot import BootTimeline
from sitl.faults import Faults
from sitl.plants.base import Plant
from sitl.px4_events import EventSender
from sitl.sensors import PRESETS, SensorModel

PX4_DEFAULT_URLS = ("udpout://127.0.0.1:14540", "udpout://127.0.0.1:14550")
# ArduPilot's SITL (libraries/AP_HAL_SITL): SERIAL0 "tcp:0:wait", SERIAL1 "tcp:2", SERIAL2 "tcp:3", each TCP port
# the base port plus that number; the base port 5760, or 5760 + 10 * instance (-I) when --base-port is not given
ARDUPILOT_BASE_PORT = 5760
ARDUPILOT_SERIAL_OFFSETS = (0, 2, 3)  # SERIAL0 (the primary: the clock waits for its connection), SERIAL1, SERIAL2


def ardupilot_urls(base_port: int = ARDUPILOT_BASE_PORT) -> tuple[str, ...]:
    """The ArduPilot flavour's default endpoints: SERIAL0, SERIAL1 and SERIAL2 on TCP, as ArduPilot's SITL serves."""
    return tuple(f"tcpin://127.0.0.1:{base_port + k}" for k in ARDUPILOT_SERIAL_OFFSETS)


ARDUPILOT_DEFAULT_URLS = ardupilot_urls()
PLANTS: tuple[PlantName, ...] = get_args(PlantName)  # ("quad", "pvtol", "jsbsim")
AUTOPILOTS: tuple[FlavourName, ...] = get_args(FlavourName)  # ("px4", "ardupilot")


@dataclass(frozen=True)
class SitlConfig:
    """Everything a SITL run needs; validated when built."""

    plant: PlantName = "quad"
    autopilot: FlavourName = "px4"
    mavlink: tuple[str, ...] = ()
    speedup: float = 1.0  # 0 = as fast as possible
    lockstep: bool = False
    lockstep_timeout_s: float = 0.25  # wall time; then free-run until setpoints resume
    lockstep_free_start: float = 0.0  # > 0: run free at this speed-up from t = 0 to the first setpoint (0: wait)
    seed: int = 0
    physics_hz: float = 500.0
    sensors: SensorModel = field(default_factory=lambda: PRESETS["mocap"])
    faults: Faults = field(default_factory=Faults)
    sysid: int = 1
    # the boot's end [sim s]: estimator converged, GPS in use (sitl.boot); None: the real SITL's timeline (ArduPilot
    # 41 s, PX4 34.3 s), 0: fast-forwarded, ready at once
    boot_s: float | None = None
    real_quad: bool = True  # the quad plant: the flavour's real SITL model's numbers (False: a generic 1.5 kg quad)
    signing_key: bytes | None = None
    pvtol_eps_m: float = 0.0
    ground_release_m_s: float = 0.0  # quad: ArduPilot SITL's ground, held until this upward speed (QuadParams)
    # PX4: say everything in STATUSTEXT on every link, no EVENT (as the flavour did before it spoke PX4 v1.15's
    # events: sitl.px4_events)
    px4_statustext: bool = False
    # PX4 on SIH: EKF2's attitude reaches the attitude loop 0, 1 or 2 steps after its sample, as the real SIH's does
    # in one boot or another (sitl.autopilot.px4 PX4_ATTITUDE_LAG); None: drawn from the seed
    px4_attitude_lag: int | None = None
    # ArduPilot with its default endpoints: SERIAL0's TCP port (None: 5760 + 10 * instance, as ArduPilot's
    # --base-port and -I); SERIAL1 and SERIAL2 on base + 2 and + 3
    base_port: int | None = None
    instance: int = 0
    # the plant a user's flight identified (pvtol-mav tune --from-log): the roll and pitch attitude gain of the inner
    # loop [1/s] instead of the autopilot's default, and the hover collective [0..1] (the quad's or PVTOL's mass
    # scaled to it); None: as the model has them
    inner_att_p: float | None = None
    hover_thrust: float | None = None
    # the autopilot's parameters at boot, as ArduPilot's SITL --defaults FILE (e.g. GUID_OPTIONS 8): name -> value
    params: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {', '.join(PLANTS)}; got {self.plant!r}")
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}; got {self.autopilot!r}")
        if not (math.isfinite(self.speedup) and self.speedup >= 0):
            raise ValueError(f"speedup must be >= 0 (0: as fast as possible), got {self.speedup!r}")
        if not 50.0 <= self.physics_hz <= 5000.0:
            raise ValueError(f"physics_hz must be in [50, 5000], got {self.physics_hz!r}")
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid must be in [1, 255], got {self.sysid!r}")
        if not (math.isfinite(self.ground_release_m_s) and 0.0 <= self.ground_release_m_s <= 10.0):
            raise ValueError(f"ground_release_m_s must be in [0, 10], got {self.ground_release_m_s!r}")
        if self.boot_s is not None and not (math.isfinite(self.boot_s) and self.boot_s >= 0):
            raise ValueError(f"boot_s must be >= 0 (0: fast-forward) or None (the real timeline), got {self.boot_s!r}")
        if self.px4_attitude_lag not in (None, 0, 1, 2):
            raise ValueError(
                f"px4_attitude_lag must be 0, 1, 2 or None (drawn from the seed), got {self.px4_attitude_lag!r}"
            )
        if not (math.isfinite(self.lockstep_timeout_s) and 0.01 <= self.lockstep_timeout_s <= 60.0):
            raise ValueError(f"lockstep_timeout_s must be in [0.01, 60], got {self.lockstep_timeout_s!r}")
        if self.inner_att_p is not None and not (math.isfinite(self.inner_att_p) and 0.5 <= self.inner_att_p <= 50.0):
            raise ValueError(f"inner_att_p must be in [0.5, 50] 1/s, got {self.inner_att_p!r}")
        if self.hover_thrust is not None and not (math.isfinite(self.hover_thrust) and 0.1 <= self.hover_thrust <= 0.8):
            raise ValueError(f"hover_thrust must be in [0.1, 0.8], got {self.hover_thrust!r}")
        if self.hover_thrust is not None and self.plant == "jsbsim":
            raise ValueError("hover_thrust: not for the jsbsim plant (its model is JSBSim's)")
        if not 0 <= self.instance <= 5000:
            raise ValueError(f"instance (-I) must be in 0..5000, got {self.instance!r}")
        top = 65535 - ARDUPILOT_SERIAL_OFFSETS[-1]
        if not 1 <= self.serial0_port <= top:
            raise ValueError(f"the base port (SERIAL0's, --base-port / 5760 + 10 * -I) must be in 1..{top} (SERIAL2 "
                             f"is on base + 3), got {self.serial0_port}")  # fmt: skip

    @property
    def serial0_port(self) -> int:
        """ArduPilot: SERIAL0's TCP port, ``base_port`` or 5760 + 10 * ``instance``."""
        return self.base_port if self.base_port is not None else ARDUPILOT_BASE_PORT + 10 * self.instance

    @property
    def waits_for_serial0(self) -> bool:
        """ArduPilot on its default endpoints: the clock starts when SERIAL0 has a connection ("tcp:0:wait")."""
        return self.autopilot == "ardupilot" and not self.mavlink

    @property
    def urls(self) -> tuple[str, ...]:
        if self.mavlink:
            return self.mavlink
        return PX4_DEFAULT_URLS if self.autopilot == "px4" else ardupilot_urls(self.serial0_port)


def make_plant(name: PlantName, eps_m: float = 0.0, thrust_linear: bool = False, quad: str = "generic",
               ground_release_m_s: float = 0.0) -> Plant:  # fmt: skip
    """The plant ``name``. ``thrust_linear``: the motor outputs are linearised so that the collective is a thrust
    fraction (ArduPilot's MOT_THST_EXPO on these ideal motors); otherwise it is PX4's raw command. ``quad``: the
    quad's numbers, ``"ardupilot"`` or ``"px4"`` from that real SITL's model (``sitl.plants.quad``), or the
    ``"generic"`` 1.5 kg quad. ``ground_release_m_s``: the quad's ground holds it until that upward speed
    (ArduPilot SITL's leap)."""
    fac = 1.0 if thrust_linear else 0.0
    if name == "quad":
        from sitl.plants.quad import ARDUPILOT_QUAD, PX4_SIH_QUAD, QuadParams, QuadPlant

        models = {"ardupilot": ARDUPILOT_QUAD, "px4": PX4_SIH_QUAD, "generic": QuadParams()}
        if quad not in models:
            raise ValueError(f"quad must be one of {', '.join(models)}; got {quad!r}")
        return QuadPlant(replace(models[quad], thr_mdl_fac=fac, ground_release_m_s=ground_release_m_s))
    if name == "pvtol":
        from sitl.plants.pvtol import PvtolParams, PvtolPlant

        return PvtolPlant(PvtolParams(eps_m=eps_m, thr_mdl_fac=fac))
    from sitl.plants.jsbsim_f450 import JsbsimF450

    return JsbsimF450()


def with_hover(plant: Plant, hover: float) -> Plant:
    """The quad or PVTOL ``plant`` with its mass scaled so that its hover collective is ``hover``."""
    from sitl.plants.pvtol import PvtolPlant
    from sitl.plants.quad import QuadPlant

    if not isinstance(plant, (QuadPlant, PvtolPlant)):
        raise ValueError(f"hover_thrust: not for {type(plant).__name__}")
    p = plant.params
    linear = getattr(p, "linear_motors", False)

    def weight_ratio(c: float) -> float:  # weight over full thrust for a hover collective c = (1 - f) u + f u^2
        f = p.thr_mdl_fac
        u = c if f <= 0 else (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * c)) / (2 * f)
        return u if linear else u * u

    scale = weight_ratio(hover) / weight_ratio(plant.hover_collective())
    if isinstance(plant, QuadPlant):
        return QuadPlant(replace(plant.params, mass_kg=plant.params.mass_kg * scale))
    return PvtolPlant(replace(plant.params, mass_kg=plant.params.mass_kg * scale))


def make_autopilot(flavour: FlavourName, hover: float, sysid: int, boot: BootTimeline | None = None,
                   px4_events: bool = True, range_aid: bool = False) -> Autopilot:  # fmt: skip
    if flavour == "px4":
        ap = Px4Autopilot(px4_params(hover, range_aid), hover, sysid=sysid, boot=boot)
        if px4_events:
            ap.px4_events = EventSender(ap.frames)
        return ap
    return ArduPilotAutopilot(ardupilot_params(hover), hover, sysid=sysid, boot=boot)

