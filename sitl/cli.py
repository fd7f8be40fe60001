"""``pvtol-mav sitl`` / ``python -m sitl``: run the built-in SITL."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from pvtol_mav.cli.common import add_deprecated
from pvtol_mav.link.signing import SigningKeyError, load_signing_key
from sitl.faults import FaultConfigError, LinkFaults, WindModel, load_faults
from sitl.link import LinkError, pymavlink_device
from sitl.parent import exit_with_parent
from sitl.runner import AUTOPILOTS, PLANTS, Sitl, SitlConfig
from sitl.sensors import PRESETS

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", choices=PLANTS, default="quad", help="physics model (default quad)")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="px4", help="autopilot flavour (default px4)")
    p.add_argument(
        "--connect", action="append", metavar="URL",
        help="the vehicle's MAVLink endpoint, repeatable: udpout://HOST:PORT, udpin://HOST:PORT, tcpin://HOST:PORT "
        "(pymavlink spellings too). Default: PX4 sends to udpout://127.0.0.1:14540 and :14550; ArduPilot serves "
        "tcpin://127.0.0.1:5760, :5762 and :5763 (SERIAL0, 1, 2; see --base-port)",
    )  # fmt: skip
    add_deprecated(p, "--mavlink", "--connect", append=True, metavar="URL")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="simulated seconds per wall second (0: flat out; default 1)")  # fmt: skip
    p.add_argument("--lockstep", action="store_true", help="advance a frame only when the controller's setpoint came")
    p.add_argument(
        "--lockstep-free-start",
        type=float,
        default=0.0,
        metavar="SPEEDUP",
        help="lockstep: run free at SPEEDUP times real time until the first setpoint instead of waiting at t = 0 "
        "(default 0: wait)",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=0.25,
        metavar="S",
        help="lockstep: run free after this long [wall s] without a setpoint (default 0.25)",
    )
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after this many simulated seconds (default: run until stopped)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (noise, faults) (default 0)")
    p.add_argument("--physics-hz", type=float, default=500.0, help="physics rate (default 500)")
    p.add_argument(
        "--sensors", choices=["auto", *sorted(PRESETS)], default="auto",
        help="sensor/estimate preset (default auto: the flavour's real SITL's estimate on its quad, ArduPilot ekf3, "
        "PX4 px4-stock; mocap on the other plants and --generic-quad)",
    )  # fmt: skip
    p.add_argument("--faults", metavar="FILE.toml",
                   help="fault file: [uplink] [downlink] [wind], dropouts, pilot (default: none)")  # fmt: skip
    p.add_argument("--loss", type=float, help="packet loss probability, both directions (default 0)")
    p.add_argument("--latency-ms", type=float, metavar="MS", help="added one-way latency [ms], both directions "
                   "(default 0)")  # fmt: skip
    add_deprecated(p, "--latency", "--latency-ms", scale=1e3, type=float, metavar="S")
    p.add_argument("--jitter-ms", type=float, metavar="MS", help="added jitter [ms], both directions (default 0)")
    add_deprecated(p, "--jitter", "--jitter-ms", scale=1e3, type=float, metavar="S")
    p.add_argument("--gusts", type=float, metavar="M_S",
                   help="gust peak [m/s] (one every ~5 s on average; default 0: none)")  # fmt: skip
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument(
        "--boot-s", type=float, default=None, metavar="S",
        help="the boot's end [sim s]: estimator converged, GPS in use, its stages scaled to it (default: the real "
        "SITL's timeline, ArduPilot 41 s, PX4 34.3 s; 0: fast-forward, ready at once)",
    )  # fmt: skip
    p.add_argument(
        "--generic-quad", action="store_true",
        help="quad plant: a generic 1.5 kg quad instead of the flavour's real SITL model (ArduPilot's SIM_Frame "
        "default, PX4's SIH)",
    )  # fmt: skip
    add_deprecated(p, "--ekf-ready", "--boot-s", dest="boot_s", type=float, metavar="S")
    p.add_argument("--px4-statustext", action="store_true",
                   help="PX4: say everything in STATUSTEXT on every link, no EVENT (default: as PX4 v1.15, events, "
                   "STATUSTEXT only where a ground station's HEARTBEAT is heard)")  # fmt: skip
    p.add_argument("--px4-attitude-lag", type=int, choices=(0, 1, 2), default=None,
                   help="PX4: EKF2's attitude reaches the attitude loop this many 4 ms steps late, as the real SIH's "
                   "does in one boot or another (default: drawn from the seed, 60/33/7 %%)")  # fmt: skip
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (64 hex chars); unsigned is refused (default: none)")  # fmt: skip
    p.add_argument("--eps-m", type=float, default=0.0, metavar="M",
                   help="pvtol plant: epsilon of (2.1) [m] (default 0)")  # fmt: skip
    add_deprecated(p, "--eps", "--eps-m", type=float, metavar="M")
    p.add_argument("--ground-release", type=float, default=None, metavar="M_S",
                   help="quad: hold the vehicle on the ground until its upward speed reaches this, then let it leap "
                   "(default: 1.2 with ArduPilot on its SITL's quad, as ArduPilot's SITL; else 0: off)")  # fmt: skip
    p.add_argument("--inner-att-p", type=float, default=None, metavar="PER_S",
                   help="the inner loop's roll and pitch attitude gain [1/s] (as PX4 MC_ROLL_P; default: the "
                   "autopilot's, 6.5 on PX4, ArduPilot's ATC_ANG_RLL_P 4.5 on its quad)")  # fmt: skip
    p.add_argument("--hover-thrust", type=float, default=None, metavar="C",
                   help="quad and pvtol plants: the hover collective [0..1], the mass scaled to it (default: the "
                   "model's)")  # fmt: skip
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="the autopilot's parameter at boot, repeatable, as ArduPilot's SITL --defaults (e.g. "
                   "GUID_OPTIONS=8: ArduPilot's thrust meaning; default: the flavour's defaults)")  # fmt: skip
    p.add_argument("--summary", metavar="FILE.json",
                   help="write the true final state and extent here on exit (default: none)")  # fmt: skip
    p.add_argument(
        "--outlive-parent", action="store_true",
        help="keep running when the process that started it is gone (default: stop, so that no SITL is orphaned)",
    )  # fmt: skip
    p.add_argument("--base-port", type=int, metavar="PORT",
                   help="ArduPilot, on its default endpoints: SERIAL0's TCP port, SERIAL1 and SERIAL2 on PORT + 2 and "
                   "+ 3, as ArduPilot's SITL (default 5760 + 10 * instance: 5760, 5762, 5763; the clock starts when "
                   "SERIAL0 has a connection)")  # fmt: skip
    p.add_argument("-I", "--instance", type=int, default=0, metavar="N",
                   help="ArduPilot: the instance, as ArduPilot's SITL -I: its ports 10 * N higher (default 0)")


# what the real SITLs' quads fly on (docs/fidelity.md): ArduCopter's EKF3 on SIM_Aircraft's holding ground, PX4
# SIH's EKF2 with its simulated GPS and its range aid off ("gps": EKF2_RNG_CTRL 0, what the service asks a PX4
# user for before arming; "px4-stock" is PX4's default, the conditional range aid whose height sinks against the
# truth, reported as EKF2_RNG_CTRL 1 by the built-in PX4 flavour)
MATCHING_SENSORS = {"ardupilot": "ekf3", "px4": "gps"}
ARDUPILOT_GROUND_RELEASE_M_S = 1.2


def matching_models(autopilot: str) -> tuple[str, float]:
    """The sensor preset and ground release [m/s] of the flavour's real SITL on its quad."""
    return MATCHING_SENSORS[autopilot], ARDUPILOT_GROUND_RELEASE_M_S if autopilot == "ardupilot" else 0.0


def matching_defaults(args: argparse.Namespace) -> tuple[str, float]:
    """The sensor preset and ground release the command line leaves to the flavour: its real SITL's on its quad
    (``matching_models``), a motion-capture estimate on a plain ground elsewhere."""
    sensors, release = (
        matching_models(args.autopilot) if args.plant == "quad" and not args.generic_quad else ("mocap", 0.0)
    )
    if args.sensors not in (None, "auto"):
        sensors = args.sensors
    if args.ground_release is not None:
        release = args.ground_release
    return sensors, release


def _param(arg: str) -> tuple[str, float]:
    name, sep, value = arg.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name.strip().upper(), float(value)
    except ValueError:
        raise SystemExit(f"--param {arg!r}: expected NAME=VALUE, e.g. GUID_OPTIONS=8") from None


def config_from_args(args: argparse.Namespace) -> SitlConfig:
    sensors, release = matching_defaults(args)
    for url in args.connect or ():
        pymavlink_device(url)  # validate early, one clear line
    faults = load_faults(args.faults) if args.faults else None
    cfg = SitlConfig(
        plant=args.plant, autopilot=args.autopilot, mavlink=tuple(args.connect or ()), speedup=args.speedup,
        lockstep=args.lockstep, lockstep_free_start=args.lockstep_free_start,
        lockstep_timeout_s=args.lockstep_timeout, seed=args.seed,
        physics_hz=args.physics_hz, sensors=PRESETS[sensors], sysid=args.sysid, boot_s=args.boot_s,
        real_quad=not args.generic_quad,
        signing_key=load_signing_key(args.signing_key) if args.signing_key else None, pvtol_eps_m=args.eps_m,
        ground_release_m_s=release, px4_statustext=args.px4_statustext,
        px4_attitude_lag=args.px4_attitude_lag, inner_att_p=args.inner_att_p, hover_thrust=args.hover_thrust,
    )  # fmt: skip
    if faults is not None:
        cfg = replace(cfg, faults=faults)
    cfg = replace(cfg, base_port=args.base_port, instance=args.instance, params=tuple(_param(a) for a in args.param))
    link: dict[str, Any] = {}
    if args.loss is not None:
        link["loss"] = args.loss
    if args.latency_ms is not None:
        link["latency_s"] = args.latency_ms / 1e3
    if args.jitter_ms is not None:
        link["jitter_s"] = args.jitter_ms / 1e3
    if link:
        lf = LinkFaults(**link)
        cfg = replace(cfg, faults=replace(cfg.faults, uplink=lf, downlink=lf))
    if args.gusts:
        cfg = replace(cfg, faults=replace(cfg.faults, wind=WindModel(gust_peak_m_s=args.gusts, gust_rate_hz=0.2)))
    return cfg


def run(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
    except (ValueError, LinkError, FaultConfigError, SigningKeyError) as exc:
        print(f"pvtol-mav sitl: error: {exc}", file=sys.stderr)
        return 2
    sitl = Sitl(cfg)
    try:
        sitl.open()
    except OSError as exc:
        print(f"pvtol-mav sitl: error: cannot open MAVLink endpoint: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum: int, frame: Any) -> None:
        sitl.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if not args.outlive_parent:
        exit_with_parent(sitl.stop)
    log.info(
        "SITL %s/%s, physics %g Hz, speed-up %s%s; endpoints %s", cfg.plant, cfg.autopilot, cfg.physics_hz,
        cfg.speedup or "max", ", lockstep" if cfg.lockstep else "", ", ".join(cfg.urls),
    )  # fmt: skip
    try:
        sitl.run(args.duration)
    finally:
        counters = sitl.all_counters()
        if args.summary:
            import json
            from pathlib import Path

            Path(args.summary).write_text(json.dumps(sitl.summary(), indent=2))
        sitl.close()
    log.info("stopped at t=%.2fs; counters %s", sitl.t_s, counters)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sitl", description="The built-in MAVLink SITL of pvtol-mav.")
    add_arguments(p)
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings (default: info)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, format="%(asctime)s sitl: %(message)s")
    return run(args)
