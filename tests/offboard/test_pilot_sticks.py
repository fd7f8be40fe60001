"""Pitch and yaw from the pilot, as each autopilot reads them: a scripted ground station moves the sticks the way
that autopilot takes them from one (PX4: MANUAL_CONTROL, its SITL being joystick-only with no RC map; ArduPilot:
RC_CHANNELS_OVERRIDE on RCMAP_PITCH 2 and RCMAP_YAW 4, a low channel-2 pulse forward), the built-in SITL reads them
with the flavour's own stick code and parameters (``sitl/autopilot/rc.py``), and the service, with the stick map it
read from the autopilot's parameters (``pvtol_mav/link/dialects/sticks.py``), follows them in ``sticks`` mode
while the laws hold the plane (lateral position and altitude); in ``hold`` mode its loops hold along-track and
heading and the same sticks change nothing. The same stick pitches the service the way it pitches the flavour's own
altitude-holding stick mode (ALT_HOLD, ALTCTL), in sign and in share of full stick. In lockstep, the pilot's script
in the vehicle's time (time_boot_ms)."""

from __future__ import annotations

import contextlib
import itertools
import math
import socket
import threading
from pathlib import Path
from typing import Any

import pytest

from pvtol_mav.logs import read_log
from sitl.geometry import euler_from_quat
from tests.offboard.harness import MOCAP, config, fly_once, sitl_for
from tests.sitl.harness import Client, in_process, run_for

pytestmark = pytest.mark.integration
LOCKSTEP = ("--lockstep", "--speedup", "0")
FLAVOURS = ("px4", "ardupilot")
MAX_PITCH_DEG, MAX_YAW_RATE_DEG_S = 15.0, 60.0  # the configuration's defaults
# the sticks in each flavour's terms: PX4 a joystick's MANUAL_CONTROL x (pitch) and r (yaw) [1/1000] (its SITL:
# COM_RC_IN_MODE 1, RC_MAP_* 0); ArduPilot RC_CHANNELS_OVERRIDE channels 2 and 4 [us] (RC2/RC4 1000-1500-2000 us,
# dead zone 20; ALT_HOLD pitches nose down for a low channel 2)
STICKS = {"px4": {"forward": 200, "back": -200, "centre": 0, "yaw": 250, "yaw_centre": 0},
          "ardupilot": {"forward": 1400, "back": 1600, "centre": 1500, "yaw": 1620, "yaw_centre": 1500}}  # fmt: skip
# the same sticks as each autopilot normalises them (forward +, right +): PX4 x / 1000, r / 1000; ArduPilot
# RC_Channel::norm_input_dz: (1400 - 1480) / (1480 - 1000) (+ nose up), (1620 - 1520) / (2000 - 1520)
READ_AS = {"px4": (0.2, 0.25), "ardupilot": (80 / 480, 100 / 480)}


def autopilot_reads(flavour: str, pulse_or_axis: int, stick: str) -> float:
    """A stick value as the flavour's autopilot reads it (forward +, right +), from its stock calibration."""
    if flavour == "px4":
        return pulse_or_axis / 1000.0
    lo, trim, hi, dz = 1000, 1500, 2000, 20
    v = (pulse_or_axis - (trim - dz)) / (trim - dz - lo) if pulse_or_axis < trim - dz else \
        (pulse_or_axis - (trim + dz)) / (hi - trim - dz) if pulse_or_axis > trim + dz else 0.0  # fmt: skip
    return -v if stick == "pitch" else v


class ScriptedPilot:
    """On the SITL's telemetry: from the first time the vehicle is up 0.9 m (t_h), pitch forward for 1.5 s, back
    for 1.5 s, centred; from t_h + 6 s yaw right for 2 s, centred; in the flavour's terms (``STICKS``). On PX4 also
    an RC override that PX4 does not read (full forward, full left): nothing may follow it. Keeps what the autopilot
    says it read: ArduPilot's RC_CHANNELS, PX4's MANUAL_CONTROL (its manual_control_setpoint)."""

    def __init__(self, flavour: str) -> None:
        self.flavour = flavour
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.client = Client(sysid=255, compid=190)
        self.parser = Client().decoder
        self.parser.robust_parsing = True
        self.stop = threading.Event()
        self.read: list[tuple[int, float, float]] = []  # (time_boot_ms, pitch, yaw) as the autopilot read them
        self.t_ms = 0
        self.t_hover_ms: int | None = None
        self.asked = False
        self.thread = threading.Thread(target=self.run, name="pilot", daemon=True)

    def sticks(self, t_ms: int) -> tuple[str, bool]:
        """(the pitch stick: forward, back or centre; the yaw stick right) at vehicle time ``t_ms``."""
        if self.t_hover_ms is None:
            return "centre", False
        s = (t_ms - self.t_hover_ms) / 1000.0
        return ("forward" if 1.0 <= s < 2.5 else "back" if 2.5 <= s < 4.0 else "centre"), 6.0 <= s < 8.0

    def send(self, pitch: str, yaw: bool, to: tuple[str, int]) -> None:
        mav, s = self.client.mav, STICKS[self.flavour]
        p, r = s[pitch], s["yaw" if yaw else "yaw_centre"]
        if self.flavour == "px4":  # x pitch forward +, y roll, z thrust (500 centred), r yaw
            if not self.asked:  # what PX4 makes of the sticks, at 20 Hz (the service may not ask for it)
                self.asked = True
                self.sock.sendto(mav.command_long_encode(1, 1, 511, 0, 69, 50_000, 0, 0, 0, 0, 0).pack(mav), to)
            self.sock.sendto(mav.manual_control_encode(1, p, 0, 500, r, 0).pack(mav), to)
            decoy = [65535] * 18  # UINT16_MAX: this channel left alone
            decoy[1], decoy[3] = 2000, 1000
            self.sock.sendto(mav.rc_channels_override_encode(1, 1, *decoy).pack(mav), to)
            return
        rc = [65535] * 18
        rc[1], rc[3] = p, r
        self.sock.sendto(mav.rc_channels_override_encode(1, 1, *rc).pack(mav), to)

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data, sitl = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "RC_CHANNELS" and self.flavour == "ardupilot":
                    self.read.append((m.time_boot_ms, autopilot_reads("ardupilot", m.chan2_raw, "pitch"),
                                      autopilot_reads("ardupilot", m.chan4_raw, "yaw")))  # fmt: skip
                if kind == "MANUAL_CONTROL" and m.get_srcSystem() == 1:  # PX4's own, not ours routed back
                    self.read.append((self.t_ms, m.x / 1000.0, m.r / 1000.0))
                if kind != "LOCAL_POSITION_NED":
                    continue
                self.t_ms = m.time_boot_ms
                if self.t_hover_ms is None and -m.z > 0.9:
                    self.t_hover_ms = m.time_boot_ms
                self.send(*self.sticks(m.time_boot_ms), sitl)

    def __enter__(self) -> ScriptedPilot:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        with contextlib.suppress(OSError):
            self.sock.close()


Flown = tuple[Any, dict[str, list[float]], ScriptedPilot]


def _fly(flavour: str, mode: str, tmp_path: Path) -> Flown:
    with ScriptedPilot(flavour) as pilot, sitl_for(flavour, *MOCAP, *LOCKSTEP, "--connect",
                                                   f"udpout://127.0.0.1:{pilot.port}") as url:  # fmt: skip
        report = fly_once(config(url, flavour, mission={"hover_s": 14.0, "trajectory": "none"},
                                 pilot={"mode": mode}), log_dir=tmp_path)  # fmt: skip
    return report, read_log(tmp_path), pilot


@pytest.fixture(scope="module", params=FLAVOURS)
def sticks_flight(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Flown]:
    """One ``sticks`` flight per flavour, for the tests below."""
    flavour = str(request.param)
    return flavour, _fly(flavour, "sticks", tmp_path_factory.mktemp(f"sticks-{flavour}"))


def _hover(log: dict[str, list[float]], key: str) -> list[float]:
    return [v for v, p in zip(log[key], log["phase"], strict=True) if p == "hover"]


def test_sticks_mode_follows_the_pilot_while_the_laws_hold_the_plane(sticks_flight: tuple[str, Flown]) -> None:
    flavour, (report, log, pilot) = sticks_flight
    assert report.ok, report.reason
    pitch_read, yaw_read = READ_AS[flavour]
    # the autopilot read the sticks as its calibration says (PX4: not the RC override it does not read)
    assert any(p == pytest.approx(pitch_read, abs=1e-6) for _, p, _ in pilot.read)
    assert any(y == pytest.approx(yaw_read, abs=1e-6) for _, _, y in pilot.read)
    assert any(n.startswith("sticks: ") for n in report.notes)  # where the service read them from
    pitch_sp = [math.degrees(v) for v in _hover(log, "sp_pitch_rad")]
    assert min(pitch_sp) == pytest.approx(-MAX_PITCH_DEG * pitch_read, abs=0.1)  # forward stick: nose down
    assert max(pitch_sp) == pytest.approx(MAX_PITCH_DEG * pitch_read, abs=0.1)
    along, yaw = _hover(log, "along_m"), _hover(log, "yaw_rad")
    assert max(along) > 0.3  # it went forward, where the pilot flew it
    # yaw right at 60 deg/s x the stick for as long as the autopilot carried it: 2 s of the pilot's script, give or
    # take the pilot's lag at each end (its thread answers on the wall clock, a lockstep run at full speed turns that
    # into vehicle time); to 3 deg (the stick reported at 20 Hz)
    read = sorted(pilot.read)
    carried = sum((t1 - t0) / 1000.0 * y for (t0, _, y), (t1, _, _) in itertools.pairwise(read))
    assert yaw_read * 1.0 <= carried <= yaw_read * 3.0  # [stick x s]: at least a second of the stick
    assert math.degrees(yaw[-1] - yaw[0]) == pytest.approx(MAX_YAW_RATE_DEG_S * carried, abs=3.0)
    # meanwhile the laws held the plane: lateral position and altitude
    lat_err = [a - b for a, b in zip(_hover(log, "lat_m"), _hover(log, "ref_lat_m"), strict=True)]
    up_err = [a - b for a, b in zip(_hover(log, "up_m"), _hover(log, "ref_up_m"), strict=True)]
    assert max(abs(e) for e in lat_err) < 0.1 and max(abs(e) for e in up_err) < 0.05


def own_stick_mode(flavour: str, pitch: str, seconds: float = 1.5) -> tuple[float, float, float]:
    """The flavour's own altitude-holding stick mode (ArduPilot ALT_HOLD, PX4 ALTCTL) on the built-in SITL, in
    process (deterministic, in simulated time): armed in it, climbed on the throttle stick to 1 m, held 2 s, then
    the pitch stick ``STICKS[flavour][pitch]`` for ``seconds``, sent as a ground station sends it. Returns (pitch
    [deg], forward speed [m/s], full stick's lean angle [deg]) at the end."""
    sitl, ep = in_process(autopilot=flavour)
    ap, gcs, s = sitl.autopilot, Client(sysid=255, compid=190), STICKS[flavour]

    def sticks(throttle: float, p: int) -> None:
        if flavour == "px4":
            sitl.handle(gcs.msg("manual_control", 1, p, 0, round(1000 * throttle), 0, 0), ep)
        else:
            rc = [65535] * 18
            rc[1], rc[2] = p, round(1000 + 1000 * throttle)
            sitl.handle(gcs.msg("rc_channels_override", 1, 1, *rc), ep)

    run_for(sitl, 3.0)
    assert ap.set_mode("ALT_HOLD" if flavour == "ardupilot" else "ALTCTL", sitl.t_s, sitl.plant.state) is None
    assert ap.arm(sitl.t_s, False, sitl.plant.state) is None
    for throttle, p, duration in ((0.8, s["centre"], None), (0.5, s["centre"], 2.0), (0.5, s[pitch], seconds)):
        t0 = sitl.t_s
        while (sitl.t_s - t0 < duration) if duration else (-sitl.plant.state.pos_ned_m[2] < 1.0):
            assert sitl.t_s - t0 < 30.0, "the own mode did not climb"
            sticks(throttle, p)
            run_for(sitl, 0.05)
    st = sitl.plant.state
    yaw = euler_from_quat(st.q)[2]
    forward = math.cos(yaw) * st.vel_ned_m_s[0] + math.sin(yaw) * st.vel_ned_m_s[1]
    return math.degrees(euler_from_quat(st.q)[1]), forward, math.degrees(ap.stick_tilt_max_rad())


def own_lean_deg(flavour: str, stick: float) -> float:
    """The flavour's altitude-holding mode's lean [deg] for a stick [-1, 1]: ArduCopter's ALT_HOLD linear to its
    ANGLE_MAX 30 deg; PX4's ALTCTL atan(stick tan(MPC_MAN_TILT_MAX 35 deg)) (StickTiltXY)."""
    if flavour == "ardupilot":
        return 30.0 * stick
    return math.degrees(math.atan(stick * math.tan(math.radians(35.0))))


def test_the_same_stick_pitches_the_service_as_the_flavours_own_stick_mode(sticks_flight: tuple[str, Flown]) -> None:
    """The forward stick, in the flavour's terms: the service's pitch setpoint (and the vehicle) nose down and the
    vehicle going forward, as in the flavour's own ALT_HOLD / ALTCTL; the service by the stick as the autopilot
    reads it times ``max_pitch_deg`` (to 0.005 of full stick), the own mode as it maps the stick (to 0.2 deg); the
    same share of full stick in both to 0.01 (ArduCopter: both linear) or 0.04 (PX4's ALTCTL tilts by atan: 0.228
    of its 35 deg for a fifth of the stick, its STABILIZED and the service 0.2)."""
    flavour, (_report, log, pilot) = sticks_flight
    assert pilot.t_hover_ms is not None
    t_h = pilot.t_hover_ms / 1000.0
    # the forward stick's last half second (from t_h + 2.0 s to 2.5 s): settled, before the back stick
    rows = [i for i, t in enumerate(log["t_s"]) if 2.0 <= t - t_h < 2.45 and log["phase"][i] == "hover"]
    assert rows
    service_sp = [math.degrees(log["sp_pitch_rad"][i]) for i in rows]
    service_pitch = [math.degrees(log["pitch_rad"][i]) for i in rows]
    own_pitch, own_forward, own_full = own_stick_mode(flavour, "forward")
    assert own_pitch < -1.0 and own_forward > 0.3  # the autopilot's own mode: nose down, forward
    assert max(service_sp) < -1.0 and max(service_pitch) < -0.5  # the service: nose down too
    along = [log["along_m"][i] for i in rows]
    assert along[-1] - along[0] > 0.05  # ... and forward
    share = {"service": sum(service_sp) / len(service_sp) / MAX_PITCH_DEG, "own": own_pitch / own_full}
    assert share["service"] == pytest.approx(-READ_AS[flavour][0], abs=0.005)  # the stick as the autopilot reads it
    assert own_pitch == pytest.approx(-own_lean_deg(flavour, READ_AS[flavour][0]), abs=0.2)
    assert share["service"] == pytest.approx(share["own"], abs=0.01 if flavour == "ardupilot" else 0.04), share
    # the back stick the other way, in the own mode too
    assert own_stick_mode(flavour, "back")[0] > 1.0


def test_hold_mode_holds_along_track_and_heading_whatever_the_sticks(tmp_path: Path) -> None:
    report, log, pilot = _fly("px4", "hold", tmp_path)
    assert report.ok, report.reason
    assert any(p == pytest.approx(READ_AS["px4"][0]) for _, p, _ in pilot.read)  # the sticks moved
    along, yaw = _hover(log, "along_m"), _hover(log, "yaw_rad")
    assert max(abs(a) for a in along) < 0.05
    assert max(abs(math.degrees(y - yaw[0])) for y in yaw) < 1.0
    assert report.hover_rms_lateral_m <= 0.02 and report.hover_rms_altitude_m <= 0.02
