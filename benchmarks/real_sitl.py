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
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from pvtol_mav.procs import start_child

ARDUPILOT_HOME = "-35.363261,149.165230,584,353"


@dataclass(frozen=True)
class RealSitl:
    """A started SITL: the URL the service connects to, its autopilot name and speed-up."""

    connect: str
    autopilot: str
    speedup: float
    workdir: Path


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


@contextlib.contextmanager
def px4_sih(speedup: float = 1.0, log: Path | None = None) -> Iterator[RealSitl]:
    """PX4 SITL with the SIH quad, fresh parameters; the service listens on UDP 14540."""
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
            yield RealSitl("udpin://127.0.0.1:14540", "px4", speedup, root)
        finally:
            _stop(proc)
            out.close()
