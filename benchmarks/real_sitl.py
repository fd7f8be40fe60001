"""Starting the real autopilots' SITLs from a cold boot: ArduCopter (``PVTOL_ARDUCOPTER``) and PX4 with SIH
(``PVTOL_PX4_BUILD``). Used by ``tests/real_sitl/`` and ``python -m benchmarks.native_vs_law``.

- ``PVTOL_ARDUCOPTER``: the ``arducopter`` binary (``./waf copter`` → ``build/sitl/bin/arducopter``);
  ``PVTOL_ARDUCOPTER_DEFAULTS``: its ``copter.parm`` (default: ``../../Tools/autotest/default_params/copter.parm``
  beside the binary's source tree, else ``copter.parm`` next to the binary). Each start runs in a fresh working
  directory (no ``eeprom.bin``: default parameters) with ``-I N`` so that its TCP port is ``5760 + 10 N``.
- ``PVTOL_PX4_BUILD``: PX4's ``build/px4_sitl_default`` directory (v1.15.x, ``bin/px4`` and ``etc/``). Each start
  uses a fresh ROOTFS (default parameters) and the SIH quad (airframe 10040); MAVLink to UDP 14540 (offboard) and
  14550 (GCS). PX4's SITL is one instance per machine.
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pvtol_mav.procs import start_child

ARDUPILOT_HOME = "-35.363261,149.165230,584,353"


@dataclass(frozen=True)
class RealSitl:
    """A started SITL: the URL the service connects to, its autopilot name and speed-up, and (PX4) its build's
    event metadata."""

    connect: str
    autopilot: str
    speedup: float
    workdir: Path
    events: Path | None = None

    def overrides(self, **sections: dict[str, Any]) -> dict[str, dict[str, Any]]:
        """``load_config`` overrides that fly this SITL: the link, PX4's event metadata, then ``sections``."""
        out: dict[str, dict[str, Any]] = {"link": {"connect": self.connect, "autopilot": self.autopilot,
                                                   "time_scale": self.speedup}}  # fmt: skip
        if self.events is not None:
            out["readiness"] = {"px4_events": str(self.events)}
        for name, values in sections.items():
            out[name] = {**out.get(name, {}), **values}
        return out


def arducopter_binary() -> Path | None:
    v = os.environ.get("PVTOL_ARDUCOPTER")
    return Path(v) if v and Path(v).is_file() else None


def px4_build() -> Path | None:
    v = os.environ.get("PVTOL_PX4_BUILD")
    return Path(v) if v and (Path(v) / "bin" / "px4").is_file() else None


def _arducopter_defaults(binary: Path) -> Path:
    env = os.environ.get("PVTOL_ARDUCOPTER_DEFAULTS")
    if env:
        return Path(env)
    for cand in (
        binary.parents[2] / "Tools" / "autotest" / "default_params" / "copter.parm",
        binary.parent / "copter.parm",
        binary.parent.parent / "copter.parm",
    ):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"copter.parm not found near {binary}: set PVTOL_ARDUCOPTER_DEFAULTS")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@contextlib.contextmanager
def arducopter(
    speedup: float = 1.0, instance: int = 0, params: dict[str, float] | None = None, log: Path | None = None
) -> Iterator[RealSitl]:
    """ArduCopter SITL, quad, default copter parameters plus ``params`` (written to an extra defaults file)."""
    binary = arducopter_binary()
    if binary is None:
        raise FileNotFoundError("PVTOL_ARDUCOPTER does not name the arducopter binary")
    defaults = [str(_arducopter_defaults(binary))]
    with tempfile.TemporaryDirectory(prefix="arducopter-") as tmp:
        work = Path(tmp)
        if params:
            extra = work / "extra.parm"
            extra.write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
            defaults.append(str(extra))
        out = open(log or os.devnull, "wb")  # noqa: SIM115 - closed below
        proc = start_child(
            [str(binary), "--model", "quad", "--speedup", f"{speedup:g}", "--slave", "0", "--defaults",
             ",".join(defaults), "--sim-address=127.0.0.1", f"-I{instance}", "--home", ARDUPILOT_HOME],
            cwd=work, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        try:
            yield RealSitl(f"tcp://127.0.0.1:{5760 + 10 * instance}", "ardupilot", speedup, work)
        finally:
            _stop(proc)
            out.close()


# A changed set-up, flown as an extra row only (a new user flies PX4's stock parameters): PX4 v1.15's conditional
# range aid (EKF2_RNG_CTRL = 1, the default) fuses SIH's rangefinder as a height measurement while a quad hovers
# slow and low, and its bias estimate random-walks with the true height: the local z held ~1 m while the vehicle
# went 0.1-2.6 m (range_height_control.cpp; the parameter's own text advises against range aid unless baro errors
# are severe). Off, the estimate stays within 0.3-0.6 m of the truth.
PX4_SIH_RANGE_AID_OFF: dict[str, int | float] = {"EKF2_RNG_CTRL": 0}


def _px4_params(params: dict[str, int | float], timeout_s: float = 60.0) -> None:
    """PARAM_SET on PX4's ground-station link (UDP 14550), each checked by its PARAM_VALUE echo."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    m = mavutil.mavlink_connection("udpin:127.0.0.1:14550", source_system=250, source_component=190)
    try:
        if m.wait_heartbeat(timeout=timeout_s) is None:
            raise RuntimeError("PX4 sent no HEARTBEAT on its ground-station link (UDP 14550)")
        for name, value in params.items():
            is_int = isinstance(value, int)
            ptype = 6 if is_int else 9  # MAV_PARAM_TYPE_INT32, REAL32; PX4 carries integers bytewise
            wire = struct.unpack("<f", struct.pack("<i", value))[0] if is_int else float(value)
            for _ in range(10):
                m.mav.param_set_send(m.target_system, m.target_component, name.encode(), wire, ptype)
                echo = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0,
                                    condition=f"PARAM_VALUE.param_id == '{name}'")  # fmt: skip
                if echo is not None:
                    got = struct.unpack("<i", struct.pack("<f", echo.param_value))[0] if is_int else echo.param_value
                    if got == value:
                        break
            else:
                raise RuntimeError(f"PX4 did not take {name} = {value}")
    finally:
        m.close()


@contextlib.contextmanager
def px4_sih(speedup: float = 1.0, log: Path | None = None,
            params: dict[str, int | float] | None = None) -> Iterator[RealSitl]:  # fmt: skip
    """PX4 SITL with the SIH quad, fresh (stock) parameters and ``params`` (default none) set over its
    ground-station link before it is handed over; the service listens on UDP 14540."""
    build = px4_build()
    if build is None:
        raise FileNotFoundError("PVTOL_PX4_BUILD does not name a PX4 build/px4_sitl_default directory")
    with tempfile.TemporaryDirectory(prefix="px4-") as tmp:
        root = Path(tmp) / "rootfs"
        root.mkdir()
        env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SYS_AUTOSTART="10040", PX4_SIMULATOR="sihsim")
        if speedup != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{speedup:g}"
        out = open(log or os.devnull, "wb")  # noqa: SIM115 - closed below
        proc = start_child(
            [str(build / "bin" / "px4"), "-d", "-s", "etc/init.d-posix/rcS", "-w", str(root), str(build / "etc")],
            cwd=build, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        try:
            _px4_params(params or {})
            events = build / "events" / "all_events.json.xz"
            yield RealSitl("udpin://127.0.0.1:14540", "px4", speedup, root, events if events.is_file() else None)
        finally:
            _stop(proc)
            out.close()
