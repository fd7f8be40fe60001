"""``pvtol-mav sitl`` / ``python -m sitl``: run the built-in SITL."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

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
        "--mavlink", action="append", metavar="URL",
        help="endpoint, repeatable: udpout://HOST:PORT, udpin://HOST:PORT, tcpin://HOST:PORT (pymavlink "
        "spellings too). Default: PX4 sends to udpout://127.0.0.1:14540 and :14550; ArduPilot serves "
        "tcpin://127.0.0.1:5760",
    )  # fmt: skip
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second (0: flat out)")
    p.add_argument("--lockstep", action="store_true", help="advance a frame only when the controller's setpoint came")
    p.add_argument(
        "--lockstep-free-start",
        type=float,
        default=0.0,
        metavar="SPEEDUP",
        help="lockstep: run free at SPEEDUP times real time until the first setpoint instead of waiting at t = 0",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=0.25,
        metavar="S",
        help="lockstep: run free after this long [wall s] without a setpoint (default 0.25)",
    )
    p.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (noise, faults)")
    p.add_argument("--physics-hz", type=float, default=500.0, help="physics rate (default 500)")
    p.add_argument(
        "--sensors", choices=["auto", *sorted(PRESETS)], default="auto",
        help="sensor/estimate preset (default auto: the flavour's real SITL's estimate on its quad, ArduPilot ekf3, "
        "PX4 gps; mocap on the other plants and --generic-quad)",
    )  # fmt: skip
    p.add_argument("--faults", metavar="FILE.toml", help="fault file: [uplink] [downlink] [wind], dropouts, pilot")
    p.add_argument("--loss", type=float, help="packet loss probability, both directions")
    p.add_argument("--latency", type=float, help="added latency [s], both directions")
    p.add_argument("--jitter", type=float, help="added jitter [s], both directions")
    p.add_argument("--gusts", type=float, help="gust peak [m/s] (one every ~5 s on average)")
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
    p.add_argument("--ekf-ready", type=float, dest="boot_s", help=argparse.SUPPRESS)  # the old name of --boot-s
    p.add_argument("--px4-statustext", action="store_true",
                   help="PX4: say everything in STATUSTEXT on every link, no EVENT (default: as PX4 v1.15, events, "
                   "STATUSTEXT only where a ground station's HEARTBEAT is heard)")  # fmt: skip
    p.add_argument("--px4-attitude-lag", type=int, choices=(0, 1, 2), default=None,
                   help="PX4: EKF2's attitude reaches the attitude loop this many 4 ms steps late, as the real SIH's "
                   "does in one boot or another (default: drawn from the seed, 60/33/7 %%)")  # fmt: skip
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key (64 hex chars); unsigned is refused")
    p.add_argument("--eps", type=float, default=0.0, help="pvtol plant: epsilon of (2.1) [m]")
    p.add_argument("--ground-release", type=float, default=None, metavar="M_S",
                   help="quad: hold the vehicle on the ground until its upward speed reaches this, then let it leap "
                   "(default: 1.2 with ArduPilot on its SITL's quad, as ArduPilot's SITL; else 0: off)")  # fmt: skip
    p.add_argument("--summary", metavar="FILE.json", help="write the true final state and extent here on exit")
    p.add_argument(
        "--outlive-parent", action="store_true",
        help="keep running when the process that started it is gone (default: stop, so that no SITL is orphaned)",
    )  # fmt: skip


# what the real SITLs' quads fly on (docs/fidelity.md): ArduCopter's EKF3 on SIM_Aircraft's holding ground, PX4
# SIH's EKF2 with its simulated GPS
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


def config_from_args(args: argparse.Namespace) -> SitlConfig:
    sensors, release = matching_defaults(args)
    for url in args.mavlink or ():
        pymavlink_device(url)  # validate early, one clear line
    faults = load_faults(args.faults) if args.faults else None
    cfg = SitlConfig(
        plant=args.plant, autopilot=args.autopilot, mavlink=tuple(args.mavlink or ()), speedup=args.speedup,
        lockstep=args.lockstep, lockstep_free_start=args.lockstep_free_start,
        lockstep_timeout_s=args.lockstep_timeout, seed=args.seed,
        physics_hz=args.physics_hz, sensors=PRESETS[sensors], sysid=args.sysid, boot_s=args.boot_s,
        real_quad=not args.generic_quad,
        signing_key=load_signing_key(args.signing_key) if args.signing_key else None, pvtol_eps_m=args.eps,
        ground_release_m_s=release, px4_statustext=args.px4_statustext,
        px4_attitude_lag=args.px4_attitude_lag,
    )  # fmt: skip
    if faults is not None:
        cfg = replace(cfg, faults=faults)
    link: dict[str, Any] = {}
    if args.loss is not None:
        link["loss"] = args.loss
    if args.latency is not None:
        link["latency_s"] = args.latency
    if args.jitter is not None:
        link["jitter_s"] = args.jitter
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
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, format="%(asctime)s sitl: %(message)s")
    return run(args)
