"""``pvtol-mav fly``, ``pvtol-mav demo`` and ``pvtol-mav plot``."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from pvtol_mav.cli.common import add_deprecated
from pvtol_mav.cli.mqtt_opts import (
    add_secret_options,
    broker_password,
    broker_username,
    command_key,
    refuse_password_in_url,
)
from pvtol_mav.config import Config, load_config
from pvtol_mav.extras import MissingExtraError
from pvtol_mav.link.urls import FORMS
from pvtol_mav.logs import log_directory
from pvtol_mav.offboard.frames import PlaneState
from pvtol_mav.offboard.report import Report
from pvtol_mav.procs import sitl_link, start_child, stop_process


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    f = sub.add_parser("fly", help="fly the mission on a PX4 or ArduPilot vehicle (or SITL) over MAVLink",
                       description="Connect to the autopilot, wait for its own verdict 'ready', take off in "
                       "OFFBOARD / GUIDED_NOGPS, fly the configuration's mission under the chapter's laws, land and "
                       "disarm; print a results table. Exit 0 when the mission flew, landed and disarmed, 1 when "
                       "it did not, 2 on a usage or configuration error.")  # fmt: skip
    add_link_options(f)
    f.add_argument("--backend", choices=("pymavlink", "mavsdk"),
                   help="what carries the link: pymavlink or MAVSDK 4.x (default: the configuration's, "
                        "pymavlink)")  # fmt: skip
    f.add_argument("--arm", action="store_true",
                   help="arm a vehicle that is not on this machine (a serial line, a non-loopback address): a real "
                        "one is armed only with this, or a typed confirmation on a terminal")  # fmt: skip
    _common(f)
    f.set_defaults(func=run_fly)
    d = sub.add_parser("demo", help="the built-in SITL and the service on loopback: take-off, hover, step, land",
                       description="Start the built-in SITL and fly the service against it on loopback: take-off, "
                       "hover, a 2 m lateral step, land, disarm. Writes LOG/flight.png, flight.csv, flight.tlog "
                       "and sitl.log (default --log pvtol-demo). Exit 0 when the mission flew, landed and "
                       "disarmed.")  # fmt: skip
    d.add_argument("--plant", choices=("quad", "pvtol", "jsbsim"), default="quad",
                   help="the SITL's physics: a 6-DOF quad, the chapter's planar PVTOL, JSBSim's F450 (needs "
                        "pip install 'pvtol-mav[jsbsim]') (default quad)")  # fmt: skip
    d.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="the SITL's autopilot flavour (default px4)")  # fmt: skip
    d.add_argument("--realtime", action="store_true", help="real time (default: lockstep at full speed)")
    d.add_argument("--backend", choices=("pymavlink", "mavsdk"),
                   help="what carries the link: pymavlink or MAVSDK 4.x (default: the configuration's, "
                        "pymavlink)")  # fmt: skip
    d.add_argument("--sitl-arg", action="append", default=[], metavar="ARG",
                   help="an extra argument for the SITL, repeatable: --sitl-arg=--sensors --sitl-arg=polhemus "
                        "(default: none)")  # fmt: skip
    d.add_argument("--gcs", type=_gcs_url, default=GCS_URL, metavar="URL",
                   help="a ground station's endpoint the SITL serves beside the service's, as PX4's SITL sends to "
                        f"14550: udpout://HOST:PORT, udpin://HOST:PORT, tcpin://HOST:PORT; none: off (default "
                        f"{GCS_URL})")  # fmt: skip
    _common(d)
    d.set_defaults(func=run_demo)
    m = sub.add_parser("monitor", help="a live terminal view of the vehicles on an MQTT broker",
                       description="Subscribe to PREFIX/+/... on the broker and show each vehicle's state, "
                       "phase and failsafes as they come.")  # fmt: skip
    m.add_argument("--mqtt", required=True, metavar="URL", help="the broker: mqtt://[user@]host[:port] (required)")
    m.add_argument("--mqtt-prefix", default="pvtol", help="topic prefix (default pvtol)")
    add_deprecated(m, "--prefix", "--mqtt-prefix")
    m.add_argument("--duration", type=float, metavar="S",
                   help="stop after this many seconds (default: until Ctrl-C)")  # fmt: skip
    add_secret_options(m, command_key=False)
    m.set_defaults(func=run_monitor)
    z = sub.add_parser("fuzz", help="fly a SITL mission while both MAVLink inputs get mutated and random packets",
                       description="Fly a built-in-SITL mission while the service's and the SITL's MAVLink inputs "
                       "get mutated frames and random packets; print what each side rejected (JSON). Exit 0 "
                       "when the flight still ended well.")  # fmt: skip
    z.add_argument("--packets", type=int, default=100_000, help="packets to each input (default 100000)")
    z.add_argument("--seed", type=int, default=0, help="seed of the mutations (default 0)")
    z.add_argument("--speedup", type=float, default=2.0, help="SITL speed-up (default 2)")
    z.add_argument("--log", type=Path, metavar="DIR", help="write the flight's CSV and tlog here (default: none)")
    z.set_defaults(func=run_fuzz_cmd)
    p = sub.add_parser("plot", help="draw a flight log: altitude, lateral position, roll and thrust, with phases",
                       description="Draw a flight log as a PNG: altitude, lateral position and roll against their "
                       "references, the thrust, with the flight's phases as bands. LOG is the service's log "
                       "directory or flight.csv, a MAVLink tlog (flight.tlog, MAVProxy's, QGroundControl's) or a "
                       "PX4 ULog (.ulg).")  # fmt: skip
    p.add_argument("log_dir", type=Path, metavar="LOG",
                   help="a log directory (its flight.csv), a .csv, a .tlog or a .ulg")  # fmt: skip
    p.add_argument("--out", type=Path, metavar="FILE.png",
                   help="where the figure goes (default: flight.png beside a CSV, LOG.png beside a tlog or "
                        "ULog)")  # fmt: skip
    p.set_defaults(func=run_plot)


def add_link_options(p: argparse.ArgumentParser) -> None:
    """``--connect`` and ``--autopilot``, as fly and serve take them."""
    p.add_argument("--connect", metavar="URL", help=f"the autopilot's MAVLink: {FORMS} (default: the "
                   "configuration's link.connect, udpin://0.0.0.0:14540, where PX4's SITL sends)")  # fmt: skip
    p.add_argument("--autopilot", choices=("auto", "px4", "ardupilot"),
                   help="the autopilot's dialect (default: the configuration's, auto: from the HEARTBEAT)")  # fmt: skip


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, metavar="FILE.toml",
                   help="flight configuration (TOML; default: every key's default, as in "
                        "examples/default.toml)")  # fmt: skip
    p.add_argument("--log", type=Path, metavar="DIR", help="write flight.csv and flight.tlog here (default: none)")
    p.add_argument("--report", type=Path, metavar="FILE.json", help="write the flight report here (default: none)")
    p.add_argument("--quiet", action="store_true", help="no live progress (default: a line per phase and second)")
    p.add_argument("--mqtt", metavar="URL", help="telemetry and commands: mqtt://[user@]host[:port], mqtts://..., "
                   "embedded (default: none)")  # fmt: skip
    p.add_argument("--mqtt-id", default="1", help="vehicle id in the topics pvtol/<id>/... (default 1)")
    p.add_argument("--mqtt-prefix", default="pvtol", help="topic prefix (default pvtol)")
    p.add_argument("--mqtt-rate", type=float, default=10.0, metavar="HZ",
                   help="state messages per second of vehicle time (default 10)")  # fmt: skip
    p.add_argument("--mqtt-ca", metavar="FILE", help="CA file for mqtts:// (default: the system's)")
    p.add_argument("--mqtt-cert", metavar="FILE", help="client certificate for mqtts:// (default: none)")
    p.add_argument("--mqtt-key", metavar="FILE", help="client key for mqtts:// (default: none)")
    p.add_argument("--mqtt-require-auth", action="store_true",
                   help="act only on commands signed with the operator's key (a key given means this too)")  # fmt: skip
    add_secret_options(p)
    p.add_argument("--command-rate", type=float, default=10.0, metavar="HZ", help="commands per second (default 10)")
    p.add_argument("--command-burst", type=int, default=20, metavar="N", help="commands in a burst (default 20)")
    p.add_argument("--command-window", type=float, default=30.0, metavar="S",
                   help="how far a signed command's time may be from ours (default 30 s)")  # fmt: skip


def _overrides(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    link: dict[str, Any] = {}
    for key in ("connect", "autopilot", "backend"):
        if getattr(args, key, None):
            link[key] = getattr(args, key)
    return {"link": link} if link else {}


class Progress:
    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet

    def __call__(self, phase: str, st: PlaneState | None) -> None:
        if self.quiet:
            return
        if st is None:
            print(f"  phase: {phase}", flush=True)
        else:
            print(f"  {phase:<10} t={st.t_s:7.2f}s  altitude {st.up_m:6.3f} m  lateral {st.lat_m:6.3f} m  "
                  f"roll {st.roll_rad * 57.29578:6.2f} deg", flush=True)  # fmt: skip


def _link(k: dict[str, float]) -> str:
    """The link flown with, in a line: the round trip, the telemetry's interval, loss and jitter."""
    parts = []
    if "rtt_ms_median" in k:
        parts.append(f"round trip {k['rtt_ms_median']:.1f} ms (p95 {k['rtt_ms_p95']:.1f})")
    if "rtt_vehicle_ms_median" in k:
        parts.append(f"on the vehicle's clock {k['rtt_vehicle_ms_median']:.0f} ms")
    elif k.get("timesync_requests"):
        parts.append("round trip n/a (no TIMESYNC answer)")
    if "telemetry_interval_ms" in k:
        parts.append(f"telemetry every {k['telemetry_interval_ms']:.0f} ms, {100 * k['telemetry_loss']:.1f} % lost, "
                     f"jitter p99 {k['telemetry_jitter_p99_ms']:.1f} ms")  # fmt: skip
    return ", ".join(parts) or "n/a"


def _gains(r: Report) -> str:
    """The gain schedule's set and its changes (offboard/schedule.py), or the configured gains."""
    if not r.gain_set:
        return "as configured (no gain schedule)"
    changes = [f"{s['from_set']} -> {s['to_set']} at {float(s['t_s']):.2f}s ({s['phase']}, {float(s['rtt_ms']):.0f} ms)"
               for s in r.gain_switches]  # fmt: skip
    return f"schedule: {r.gain_set}" + (f"; {', '.join(changes)}" if changes else "")


def _table(r: Report) -> str:
    def f(v: float, unit: str, scale: float = 1.0) -> str:
        return "n/a" if v != v else f"{v * scale:.4g} {unit}"

    rows = [
        ("result", "OK" if r.ok else f"FAILED: {r.reason}"),
        ("autopilot", r.autopilot),
        ("phases", " > ".join(r.phases)),
        ("hover RMS lateral", f(r.hover_rms_lateral_m, "cm", 100)),
        ("hover RMS altitude", f(r.hover_rms_altitude_m, "cm", 100)),
        ("final error lateral", f(r.final_error_lateral_m, "cm", 100)),
        ("final error altitude", f(r.final_error_altitude_m, "cm", 100)),
        ("step settling (5 cm)", f(r.step_settling_time_s, "s")),
        ("max roll", f(r.max_roll_deg, "deg")),
        ("setpoint rate", f(r.setpoint_rate_hz, "Hz")),
        ("link", _link(r.link)),
        ("gains", _gains(r)),
        ("landed / disarmed", f"{r.landed} / {r.disarmed}"),
        ("failsafes", ", ".join(f"{x.kind} at {x.t_s:.2f}s" for x in r.failsafes) or "none"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def _finish(r: Report, args: argparse.Namespace) -> int:
    print("\nResults\n" + _table(r))
    for n in r.notes:
        print(f"  note: {n}")
    if args.log:
        from pvtol_mav.logs import plot_flight

        try:
            fig = plot_flight(args.log)
            print(f"  figure: {fig}\n  log: {args.log / 'flight.csv'}, {args.log / 'flight.tlog'}")
        except (OSError, ValueError, MissingExtraError) as exc:
            print(f"  no figure: {exc}")
    if args.report:
        print(f"  report: {args.report}")
    return 0 if r.ok else 1


def run_fly(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, _overrides(args))
    if args.log is not None:
        args.log = log_directory(args.log)
    print(f"pvtol-mav fly: {cfg.link.connect} ({cfg.link.autopilot}, {cfg.link.backend})", flush=True)
    report = asyncio.run(_fly(cfg, args))
    return _finish(report, args)


def _mqtt(args: argparse.Namespace) -> Any:
    if not args.mqtt:
        return None
    from pvtol_mav.telemetry.mqtt import MqttSpec

    refuse_password_in_url(args.mqtt)
    return MqttSpec(args.mqtt, prefix=args.mqtt_prefix, vehicle_id=args.mqtt_id, state_rate_hz=args.mqtt_rate,
                    ca_file=args.mqtt_ca, cert_file=args.mqtt_cert, key_file=args.mqtt_key,
                    require_auth=args.mqtt_require_auth, username=broker_username(args), password=broker_password(args),
                    command_key=command_key(args), command_rate_hz=args.command_rate,
                    command_burst=args.command_burst, command_window_s=args.command_window)  # fmt: skip


async def _fly(cfg: Config, args: argparse.Namespace) -> Report:
    from pvtol_mav.runner import fly

    return await fly(cfg, log_dir=args.log, report_path=args.report, progress=Progress(args.quiet), mqtt=_mqtt(args),
                     arm=bool(getattr(args, "arm", False)), confirm_arm=_confirm_on_terminal)  # fmt: skip


async def _confirm_on_terminal(where: str) -> bool:
    """On a terminal: the operator types ``arm`` to arm the vehicle on ``where``; anywhere else: no. Read from the
    event loop (a signal meanwhile ends the flight; a thread blocked in ``input`` would hold the exit)."""
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        return False
    loop = asyncio.get_running_loop()
    answer: asyncio.Future[str] = loop.create_future()

    def readable() -> None:
        if not answer.done():
            answer.set_result(sys.stdin.readline())

    print(f"\nThe vehicle is on {where}: a real vehicle. Props clear, area clear? Type 'arm' to arm it: ", end="",
          flush=True)  # fmt: skip
    loop.add_reader(sys.stdin.fileno(), readable)
    try:
        return (await answer).strip().lower() == "arm"
    finally:
        loop.remove_reader(sys.stdin.fileno())


async def _fly_beside(sitl: subprocess.Popen[bytes], sitl_log: Path, cfg: Config, args: argparse.Namespace) -> Report:
    """The flight, while the SITL lives: a SITL that exits first ends it at once, with its last lines."""
    flight = asyncio.ensure_future(_fly(cfg, args))
    while not flight.done():
        await asyncio.wait({flight}, timeout=0.2)
        code = sitl.poll()
        if code is None or flight.done():
            continue
        flight.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await flight
        lines = sitl_log.read_text(errors="replace").strip().splitlines()[-12:]
        said = "\n    ".join(lines) or "(none)"
        print(f"  the built-in SITL exited (code {code}); its last lines ({sitl_log}):\n    {said}", flush=True)
        return Report(ok=False, reason=f"the built-in SITL exited (code {code}): {lines[-1] if lines else ''}")
    return flight.result()


GCS_URL = "udpout://127.0.0.1:14550"  # where PX4's SITL sends to a ground station (QGroundControl listens there)


def _gcs_url(text: str) -> str | None:
    """``--gcs``: an endpoint URL of the SITL's, or none."""
    from sitl.link import LinkError, pymavlink_device

    if text.strip().lower() == "none":
        return None
    try:
        pymavlink_device(text)
    except LinkError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc
    return text


def run_demo(args: argparse.Namespace) -> int:
    sitl_url, connect = sitl_link(args.autopilot)
    clock = ["--speedup", "1"] if args.realtime else ["--lockstep", "--speedup", "0"]
    overrides: dict[str, dict[str, Any]] = {"link": {"connect": connect, "autopilot": args.autopilot}}
    if args.backend:
        overrides["link"]["backend"] = args.backend
    cfg = load_config(args.config, overrides)
    args.log = log_directory(Path("pvtol-demo") if args.log is None else args.log)
    # the boot fast-forwarded (the real timeline takes ~40 s of vehicle time); --sitl-arg=--boot-s=S to see it
    cmd = [sys.executable, "-P", "-m", "sitl", "--plant", args.plant, "--autopilot", args.autopilot, "--connect",
           sitl_url, "-q", *clock, "--boot-s", "0", *args.sitl_arg]  # fmt: skip
    if args.gcs:
        cmd += ["--connect", args.gcs]  # a second endpoint: the streams, and answers to what comes on it
    print(f"pvtol-mav demo: built-in SITL ({args.plant}, {args.autopilot}, "
          f"{'real time' if args.realtime else 'lockstep'}) on {sitl_url}", flush=True)  # fmt: skip
    if args.gcs:
        print(f"  a ground station's endpoint: {args.gcs} (--gcs none: off)", flush=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # its own process group: Ctrl-C in the terminal reaches the service, which lands, and not the SITL under it;
    # what it says goes to the log directory, and its last lines to the terminal if it dies
    sitl_log = args.log / "sitl.log"
    with open(sitl_log, "wb") as out:
        sitl = start_child(cmd, env=env, process_group=0, stdout=out, stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    try:
        report = asyncio.run(_fly_beside(sitl, sitl_log, cfg, args))
    finally:
        stop_process(sitl)
    rc = _finish(report, args)
    print(f"  wall time: {time.monotonic() - t0:.1f} s")
    return rc


def run_plot(args: argparse.Namespace) -> int:
    from pvtol_mav.logs import plot_flight

    print(plot_flight(args.log_dir, args.out))
    return 0


def run_monitor(args: argparse.Namespace) -> int:
    from pvtol_mav.telemetry.monitor import monitor

    refuse_password_in_url(args.mqtt)
    user, password = broker_username(args), broker_password(args)
    try:
        return asyncio.run(monitor(args.mqtt, args.mqtt_prefix, args.duration, username=user, password=password))
    except KeyboardInterrupt:
        return 0


def run_fuzz_cmd(args: argparse.Namespace) -> int:
    import json

    from pvtol_mav.batch.fuzz import fuzz_flight

    if not 100 <= args.packets <= 10_000_000:
        raise ValueError(f"--packets must be in 100..10000000, got {args.packets}")
    r = fuzz_flight(args.packets, args.seed, args.speedup, args.log)
    rep, sitl = r.report, r.sitl.get("counters", {})
    out = {
        "packets_to_service": r.packets_to_service, "packets_to_sitl": r.packets_to_sitl, "kinds": r.kinds,
        "flight_ok": rep["ok"], "reason": rep["reason"], "hover_rms_lateral_m": rep["hover_rms_lateral_m"],
        "hover_rms_altitude_m": rep["hover_rms_altitude_m"], "service_rejected_samples": rep["rejected_samples"],
        "service_bad_data": rep["counters"].get("bad_data"), "replaced_on_route": r.replaced,
        "noise_from_elsewhere": r.from_elsewhere, "service_foreign_datagrams": rep["counters"].get("foreign_datagrams"),
        "sitl_bad_data": sitl.get("link_bad_data"),
        "sitl_rejected_setpoints": sitl.get("autopilot_attitude_target_rejected"),
        "sitl_wrong_target": sitl.get("rx_wrong_target"), "sitl_handler_errors": sitl.get("rx_handler_errors", 0),
    }  # fmt: skip
    print(json.dumps(out, indent=2))
    return 0 if rep["ok"] else 1
