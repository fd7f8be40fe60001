"""``pvtol-mav install-service``: the systemd unit with this installation's paths, its settings file and a default
``/etc/pvtol-mav/flight.toml`` (every section and key, commented: ``pvtol_mav.config_reference``).

It writes files and prints the ``systemctl`` commands to run next; it runs none of them. ``--root DIR`` writes
under a staging root (a package build, a test): the files' contents still name the final paths.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from pvtol_mav.errors import PvtolError

UNIT_PATH = Path("/etc/systemd/system/pvtol-mav.service")
ENV_PATH = Path("/etc/default/pvtol-mav")
CONFIG_PATH = Path("/etc/pvtol-mav/flight.toml")

UNIT = """\
# pvtol-mav on a companion computer (Raspberry Pi, Jetson) wired to the autopilot's TELEM port.
# Written by `pvtol-mav install-service` (the executable's path is this installation's); settings in {env}.
#   sudo useradd --system --home /var/lib/pvtol-mav --groups dialout pvtol
#   sudo systemctl daemon-reload && sudo systemctl enable --now pvtol-mav
#   journalctl -u pvtol-mav -f
[Unit]
Description=pvtol-mav offboard service (PVTOL nested-saturation laws over MAVLink)
Wants=network-online.target
After=network-online.target

[Service]
Type=notify
NotifyAccess=main
User=pvtol
Group=pvtol
SupplementaryGroups=dialout
EnvironmentFile={env}
ExecStart={exe} serve --connect ${{PVTOL_CONNECT}} --autopilot ${{PVTOL_AUTOPILOT}} --config ${{PVTOL_CONFIG}} \
--mqtt ${{PVTOL_MQTT}} --mqtt-id ${{PVTOL_MQTT_ID}} --log /var/lib/pvtol-mav/logs \
--status-file /run/pvtol-mav/status.json --quiet
# the service pings the watchdog from its event loop: a hung loop is restarted
WatchdogSec=10
Restart=on-failure
RestartSec=2
# SIGTERM in flight lands first (as `fly` does): give it the time a landing takes
TimeoutStopSec=90
KillSignal=SIGTERM
StateDirectory=pvtol-mav
RuntimeDirectory=pvtol-mav
StandardOutput=journal
StandardError=journal
SyslogIdentifier=pvtol-mav
NoNewPrivileges=true
ProtectSystem=strict
ProtectHome={protect_home}
PrivateTmp=true

[Install]
WantedBy=multi-user.target
"""

ENV = """\
# {env}: the settings of pvtol-mav.service (`pvtol-mav install-service`)
# the autopilot's TELEM port (921600 baud is PX4's TELEM2 default for a companion; ArduPilot: SERIAL2_BAUD=921)
PVTOL_CONNECT=serial:///dev/serial0:921600
PVTOL_AUTOPILOT=auto
PVTOL_CONFIG={config}
PVTOL_MQTT=mqtt://127.0.0.1:1883
PVTOL_MQTT_ID=1
"""


class InstallError(PvtolError):
    """A file the installation would overwrite, or one it cannot write."""


def executable() -> str:
    """The command that runs this installation's ``pvtol-mav``: the script beside ``sys.executable`` (a venv's
    bin/), else the one on PATH, else ``python -m pvtol_mav`` with this interpreter."""
    beside = Path(os.path.abspath(sys.executable)).with_name("pvtol-mav")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    found = shutil.which("pvtol-mav")
    if found:
        return os.path.abspath(found)
    return f"{os.path.abspath(sys.executable)} -m pvtol_mav"


def unit_text(exe: str, env: Path = ENV_PATH) -> str:
    """The unit for ``exe``; an executable under /home or /root keeps ProtectHome=read-only (true would hide it)."""
    under_home = any(exe.startswith(p) for p in ("/home/", "/root/", "/run/user/"))
    return UNIT.format(exe=exe, env=env, protect_home="read-only" if under_home else "true")


def env_text(config: Path = CONFIG_PATH) -> str:
    return ENV.format(env=ENV_PATH, config=config)


def files(exe: str) -> dict[Path, str]:
    """What the installation writes: final path -> contents."""
    from pvtol_mav.config_reference import default_toml

    return {UNIT_PATH: unit_text(exe), ENV_PATH: env_text(), CONFIG_PATH: default_toml()}


def _staged(root: Path, path: Path) -> Path:
    return root / path.relative_to("/")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "install-service",
        help="write the systemd unit, its settings and a default flight.toml for `pvtol-mav serve`",
        description="Write the systemd unit for `pvtol-mav serve` with this installation's executable "
        f"({UNIT_PATH}), its settings ({ENV_PATH}) and a default configuration with every section and key, "
        f"commented ({CONFIG_PATH}); then print the systemctl commands to run. It runs no systemctl.",
    )
    p.add_argument("--root", type=Path, default=Path("/"), metavar="DIR",
                   help="write under this staging root (a package build, a test); the files still name the "
                   "final paths (default: /)")  # fmt: skip
    p.add_argument("--dry-run", action="store_true", help="print what would be written, write nothing")
    p.add_argument("--force", action="store_true",
                   help=f"replace an existing {CONFIG_PATH.name} and settings file (default: refuse)")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    exe = executable()
    plan = {_staged(args.root, path): text for path, text in files(exe).items()}
    if args.dry_run:
        for path, text in plan.items():
            print(f"--- {path} ({len(text.splitlines())} lines)\n{text.rstrip()}\n")
        print(f"(dry run: nothing written; the unit runs {exe})")
        return 0
    kept = [p for p in plan if p.name != UNIT_PATH.name and p.exists()]
    if kept and not args.force:
        which = " and ".join(str(p) for p in kept)
        raise InstallError(f"{which} {'exists' if len(kept) == 1 else 'exist'} already: not overwritten (--force "
                           "replaces it, --dry-run shows what would be written)")  # fmt: skip
    for path, text in plan.items():
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            path.chmod(0o644)
        except OSError as exc:
            raise InstallError(f"cannot write {path}: {exc.strerror} (run as root, or give --root DIR)") from exc
        print(f"wrote {path}")
    print(f"\nThe unit runs {exe}. Next, as root:\n"
          "  useradd --system --home /var/lib/pvtol-mav --groups dialout pvtol   # once, if there is no such user\n"
          f"  $EDITOR {ENV_PATH}                     # the autopilot's port (PVTOL_CONNECT), MQTT\n"
          "  systemctl daemon-reload\n"
          "  systemctl enable --now pvtol-mav\n"
          "  journalctl -u pvtol-mav -f")  # fmt: skip
    return 0
