"""The compose file validates offline with the real compose binary (PyPI's compose-go), for every profile."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker" / "compose.yaml"


def compose() -> str:
    # On PATH, or next to this Python (the venv's bin/, when pytest runs from it without activation).
    exe = shutil.which("docker-compose") or shutil.which("docker-compose", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("docker-compose is not installed (the 'test' extra installs compose-go)")
    return exe


@pytest.mark.parametrize("profile", [None, "builtin", "px4", "ardupilot", "serve"])
def test_compose_file_validates(profile: str | None) -> None:
    args = [compose(), "-f", str(COMPOSE)] + (["--profile", profile] if profile else []) + ["config", "-q"]
    p = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr


def test_compose_services_per_profile() -> None:
    out = subprocess.run([compose(), "-f", str(COMPOSE), "--profile", "builtin", "config", "--services"],
                         capture_output=True, text=True, timeout=60).stdout.split()  # fmt: skip
    assert set(out) == {"mosquitto", "sitl", "service"}
    px4 = subprocess.run([compose(), "-f", str(COMPOSE), "--profile", "px4", "config", "--services"],
                         capture_output=True, text=True, timeout=60).stdout.split()  # fmt: skip
    assert set(px4) == {"mosquitto", "px4", "service"}
    serve = subprocess.run([compose(), "-f", str(COMPOSE), "--profile", "serve", "config", "--services"],
                           capture_output=True, text=True, timeout=60).stdout.split()  # fmt: skip
    assert set(serve) == {"mosquitto", "sitl-serve", "serve"}


def test_image_builds_for_arm64_and_checks_the_link() -> None:
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert "ARG TARGETARCH" in text and "--platform linux/amd64,linux/arm64" in text
    assert "--only-binary=:all:" in text  # arm64: wheels only, no x86-only package (JSBSim is an extra)
    assert "pvtol-mav health" in text
    pyproject = (ROOT / "pyproject.toml").read_text()
    deps = pyproject[pyproject.index("dependencies = [") : pyproject.index("]", pyproject.index("dependencies = ["))]
    assert "jsbsim" not in deps


def test_dockerfile_runs_as_a_user_with_a_health_check() -> None:
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert "FROM python:3.11-slim" in text and "\nUSER pvtol" in text and "HEALTHCHECK" in text


# --- The px4 and ardupilot profiles: images built here from upstream sources at pinned tags ---------------------

DOCKER = ROOT / "docker"
SITL_DOCKERFILES = {"px4": "px4-sitl.Dockerfile", "ardupilot": "ardupilot-sitl.Dockerfile"}
# Variables of compose.yaml that would change what these tests see if the caller's shell had them set.
_COMPOSE_VARS = (
    "SITL_PLANT", "SITL_AUTOPILOT", "SITL_SPEEDUP", "SITL_SENSORS", "GCS_HOST", "PVTOL_CONNECT", "PVTOL_AUTOPILOT",
    "PVTOL_CONFIG", "PVTOL_IMAGE", "PVTOL_LOGS", "VEHICLE_ID", "MQTT_PORT", "MOSQUITTO_IMAGE", "PX4_SITL_IMAGE",
    "ARDUPILOT_SITL_IMAGE", "ARDUPILOT_GUID_OPTIONS", "ARDUPILOT_PARAMS", "PVTOL_SERVE_CONNECT",
)  # fmt: skip


def config(profile: str, **env: str) -> dict[str, Any]:
    """The resolved compose model (``config --format json``) for one profile, with only ``env`` set."""
    environ = {k: v for k, v in os.environ.items() if k not in _COMPOSE_VARS} | env
    p = subprocess.run([compose(), "-f", str(COMPOSE), "--profile", profile, "config", "--format", "json"],
                       capture_output=True, text=True, timeout=60, env=environ)  # fmt: skip
    assert p.returncode == 0, p.stderr
    model: dict[str, Any] = json.loads(p.stdout)
    return model


def final_stage(dockerfile: str) -> str:
    """The text of the last stage (from its FROM on)."""
    text = (DOCKER / dockerfile).read_text()
    return text[text.rindex("\nFROM ") :]


@pytest.mark.parametrize("profile", ["px4", "ardupilot"])
def test_sitl_profiles_build_their_image_from_a_dockerfile_here(profile: str) -> None:
    svc = config(profile)["services"][profile]
    assert Path(svc["build"]["context"]) == DOCKER
    assert svc["build"]["dockerfile"] == SITL_DOCKERFILES[profile]
    assert (DOCKER / svc["build"]["dockerfile"]).is_file()
    # The image name is only the local build's tag; it is never pulled (a registry's image of that name could be
    # anyone's).
    assert svc["image"].startswith("pvtol-mav/") and svc["pull_policy"] == "build"
    assert svc["init"] is True  # PID 1 forwards SIGTERM
    assert "command" not in svc or svc["command"] is None  # the image's entrypoint starts the SITL


def test_no_third_party_sitl_image_is_left() -> None:
    text = COMPOSE.read_text()
    assert "radarku" not in text and "jonasvautherin" not in text
    for profile in ("builtin", "px4", "ardupilot"):
        for name, svc in config(profile)["services"].items():
            # Every image is built here except the broker's (Eclipse's official image).
            assert "build" in svc or svc["image"] == "eclipse-mosquitto:2", name


def test_sitl_profiles_variables() -> None:
    px4 = config("px4")
    assert px4["services"]["px4"]["environment"]["PX4_OFFBOARD_HOST"] == "service"
    assert px4["services"]["px4"]["environment"]["PX4_SIM_SPEED_FACTOR"] == "1"
    assert "--connect=udpin://0.0.0.0:14540" in px4["services"]["service"]["command"]  # where PX4 sends
    assert config("px4", SITL_SPEEDUP="4")["services"]["px4"]["environment"]["PX4_SIM_SPEED_FACTOR"] == "4"
    assert config("px4", PX4_SITL_IMAGE="me/px4:x")["services"]["px4"]["image"] == "me/px4:x"

    ap = config("ardupilot", PVTOL_CONNECT="tcp://ardupilot:5760", PVTOL_AUTOPILOT="ardupilot")
    env = ap["services"]["ardupilot"]["environment"]
    assert env["ARDUPILOT_PARAMS"].split() == ["GUID_OPTIONS=0"] and env["SITL_SPEEDUP"] == "1"
    assert {"--connect=tcp://ardupilot:5760", "--autopilot=ardupilot"} <= set(ap["services"]["service"]["command"])
    dep = ap["services"]["service"]["depends_on"]["ardupilot"]
    assert dep["condition"] == "service_healthy" and dep["required"] is False  # not there in the other profiles
    env = config("ardupilot", ARDUPILOT_GUID_OPTIONS="8", ARDUPILOT_PARAMS="SIM_WIND_SPD=0", SITL_SPEEDUP="2")[
        "services"
    ]["ardupilot"]["environment"]
    assert env["ARDUPILOT_PARAMS"].split() == ["GUID_OPTIONS=8", "SIM_WIND_SPD=0"] and env["SITL_SPEEDUP"] == "2"


def test_px4_dockerfile_pins_v1_15_4_and_builds_sih_without_gazebo() -> None:
    text = (DOCKER / "px4-sitl.Dockerfile").read_text()
    assert "ARG PX4_VERSION=v1.15.4\n" in text
    assert "ARG PX4_REPO=https://github.com/PX4/PX4-Autopilot.git\n" in text
    assert 'git clone --depth 1 --branch "${PX4_VERSION}" "${PX4_REPO}"' in text
    assert "submodule update --init --recursive --depth 1" in text
    assert "rev-parse HEAD" in text  # the checkout is checked against the tag
    assert "empy==3.3.4" in text and "pyros-genmsg" in text and "kconfiglib" in text
    assert "-DCONFIG=px4_sitl_default" in text and "ninja -C build/px4_sitl_default px4" in text
    code = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#")).lower()
    assert "gazebo" not in code and "gz" not in code.replace("gzip", "")  # no Gazebo package, target or plugin
    runtime = final_stage("px4-sitl.Dockerfile")
    assert "COPY --from=build /src/PX4-Autopilot/build/px4_sitl_default/bin" in runtime
    assert "COPY --from=build /src/PX4-Autopilot/build/px4_sitl_default/etc" in runtime
    assert "/src/PX4-Autopilot/" not in runtime.replace("/src/PX4-Autopilot/build/px4_sitl_default/", "")
    assert "\nUSER px4\n" in runtime and "HEALTHCHECK" in runtime and " bc " in runtime  # rcS needs bc
    assert 'ENTRYPOINT ["/usr/local/bin/px4-sitl-entrypoint"]' in runtime


def test_ardupilot_dockerfile_pins_a_copter_4_tag_and_builds_sitl() -> None:
    text = (DOCKER / "ardupilot-sitl.Dockerfile").read_text()
    assert re.search(r"^ARG ARDUPILOT_VERSION=Copter-4\.\d+\.\d+$", text, re.MULTILINE)
    assert "ARG ARDUPILOT_REPO=https://github.com/ArduPilot/ardupilot.git\n" in text
    assert 'git clone --recursive --depth 1 --shallow-submodules --branch "${ARDUPILOT_VERSION}"' in text
    assert "rev-parse HEAD" in text
    assert "empy==3.3.4" in text and "pymavlink" in text and "pexpect" in text
    assert "./waf configure --board sitl" in text and "./waf copter" in text
    runtime = final_stage("ardupilot-sitl.Dockerfile")
    copied = re.findall(r"^COPY --from=build (\S+) ", runtime, re.MULTILINE)
    assert copied == [
        "/src/ardupilot/build/sitl/bin/arducopter",
        "/src/ardupilot/Tools/autotest/default_params/copter.parm",
    ]
    assert "\nUSER ardupilot\n" in runtime and "HEALTHCHECK" in runtime
    assert 'ENTRYPOINT ["/usr/local/bin/ardupilot-sitl-entrypoint"]' in runtime


@pytest.mark.parametrize("dockerfile", sorted(SITL_DOCKERFILES.values()))
def test_sitl_dockerfiles_are_multi_stage_on_a_tagged_base_and_copy_only_their_context(dockerfile: str) -> None:
    text = (DOCKER / dockerfile).read_text()
    froms = re.findall(r"^FROM (\S+)", text, re.MULTILINE)
    assert froms == ["${UBUNTU}", "${UBUNTU}"] and "\nARG UBUNTU=ubuntu:22.04\n" in text
    assert "latest" not in text
    ignore = (DOCKER / ".dockerignore").read_text().split()
    for src in re.findall(r"^COPY (?!--)(\S+) ", text, re.MULTILINE):
        assert (DOCKER / src).is_file() and f"!{src}" in ignore, src


# --- The scripts the images run, exercised here with stand-ins for the binaries ----------------------------------

SH = shutil.which("sh")
needs_sh = pytest.mark.skipif(SH is None or shutil.which("getent") is None, reason="needs a POSIX sh and getent")

# The two lines of PX4 v1.15.4's ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink that px4-sitl-patch.sh changes,
# in a shortened file of the same shape.
PX4_RC_MAVLINK = """#!/bin/sh
udp_offboard_port_local=$((14580+px4_instance))
udp_offboard_port_remote=$((14540+px4_instance))
udp_gcs_port_local=$((18570+px4_instance))
mavlink start -x -u $udp_gcs_port_local -r 4000000 -f
mavlink stream -r 50 -s ATTITUDE -u $udp_gcs_port_local
mavlink start -x -u $udp_offboard_port_local -r 4000000 -f -m onboard -o $udp_offboard_port_remote
"""
ARGV_PRINTER = '#!/bin/sh\necho "cwd=$(pwd)"\nfor a in "$@"; do echo "arg=$a"; done\nenv | sort | sed "s/^/env=/"\n'


def run_sh(script: Path, env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    assert SH is not None
    base = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    return subprocess.run([SH, str(script), *args], capture_output=True, text=True, timeout=30, env=base | env)


def fake_binary(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(ARGV_PRINTER)
    path.chmod(0o755)
    return path


def printed(out: str, key: str) -> list[str]:
    return [line.split("=", 1)[1] for line in out.splitlines() if line.startswith(key + "=")]


@needs_sh
def test_px4_patch_sends_the_offboard_and_gcs_links_to_the_ips_from_the_environment(tmp_path: Path) -> None:
    rc = tmp_path / "etc" / "init.d-posix" / "px4-rc.mavlink"
    rc.parent.mkdir(parents=True)
    rc.write_text(PX4_RC_MAVLINK)
    p = run_sh(DOCKER / "px4-sitl-patch.sh", {}, str(tmp_path / "etc"))
    assert p.returncode == 0, p.stderr
    driver = tmp_path / "driver.sh"  # sources the patched file as rcS does, with `mavlink` printing its arguments
    driver.write_text(f'mavlink() {{ echo "mavlink $*"; }}\npx4_instance=0\n. "{rc}"\n')
    starts = [line for line in run_sh(driver, {}).stdout.splitlines() if line.startswith("mavlink start")]
    assert starts == ["mavlink start -x -u 18570 -r 4000000 -f",
                      "mavlink start -x -u 14580 -r 4000000 -f -m onboard -o 14540"]  # fmt: skip
    starts = [line for line in run_sh(driver, {"PX4_OFFBOARD_IP": "172.18.0.3", "PX4_GCS_IP": "10.0.0.9"})
              .stdout.splitlines() if line.startswith("mavlink start")]  # fmt: skip
    assert starts == ["mavlink start -x -u 18570 -r 4000000 -f -t 10.0.0.9",
                      "mavlink start -x -u 14580 -r 4000000 -f -m onboard -o 14540 -t 172.18.0.3"]  # fmt: skip
    # the SIH quad's height without rangefinder aiding, set after its airframe's defaults
    post = tmp_path / "etc" / "init.d-posix" / "airframes" / "10040_sihsim_quadx.post"
    assert post.read_text() == "param set EKF2_RNG_CTRL 0\n"
    # Applied twice, or to a file whose lines changed upstream: a failed build, not a silent no-op.
    again = run_sh(DOCKER / "px4-sitl-patch.sh", {}, str(tmp_path / "etc"))
    assert again.returncode != 0 and "expected exactly one line" in again.stderr


@needs_sh
def test_px4_entrypoint_starts_sih_from_a_fresh_rootfs(tmp_path: Path) -> None:
    px4_dir = tmp_path / "px4_sitl_default"
    fake_binary(px4_dir / "bin" / "px4")
    (px4_dir / "etc").mkdir()
    (tmp_path / "tmp").mkdir()
    env = {"PX4_DIR": str(px4_dir), "TMPDIR": str(tmp_path / "tmp"), "PX4_OFFBOARD_HOST": "127.0.0.1"}
    runs = [run_sh(DOCKER / "px4-sitl-entrypoint.sh", env) for _ in range(2)]
    for p in runs:
        assert p.returncode == 0, p.stderr
        args = printed(p.stdout, "arg")
        assert printed(p.stdout, "cwd") == [str(px4_dir)]
        assert args[:4] == ["-d", "-s", "etc/init.d-posix/rcS", "-w"] and args[5] == str(px4_dir / "etc")
        assert Path(args[4]).parent == tmp_path / "tmp" and Path(args[4]).is_dir()
        env = printed(p.stdout, "env")
        assert {"PX4_SIM_MODEL=sihsim_quadx", "PX4_SYS_AUTOSTART=10040", "PX4_SIMULATOR=sihsim",
                "PX4_OFFBOARD_IP=127.0.0.1"} <= set(env)  # fmt: skip
        # Real time: no PX4_SIM_SPEED_FACTOR, else rcS rewrites the failsafe timeouts (COM_OF_LOSS_T 1.0 -> 0.5 s).
        assert not any(e.startswith("PX4_SIM_SPEED_FACTOR=") for e in env)
    assert printed(runs[0].stdout, "arg")[4] != printed(runs[1].stdout, "arg")[4]  # a new rootfs each start


@needs_sh
def test_px4_entrypoint_environment(tmp_path: Path) -> None:
    px4_dir = tmp_path / "px4"
    fake_binary(px4_dir / "bin" / "px4")
    (px4_dir / "etc").mkdir()
    base = {"PX4_DIR": str(px4_dir), "TMPDIR": str(tmp_path)}
    p = run_sh(DOCKER / "px4-sitl-entrypoint.sh", base | {"PX4_SIM_SPEED_FACTOR": "2.5"})
    assert p.returncode == 0, p.stderr
    env = printed(p.stdout, "env")
    assert "PX4_SIM_SPEED_FACTOR=2.5" in env
    assert not any(e.startswith(("PX4_OFFBOARD_IP=", "PX4_GCS_IP=")) for e in env)  # unset: upstream's behaviour
    for real_time in ("", "1", "1.0"):  # as compose passes SITL_SPEEDUP's default: PX4's own default, unset
        p = run_sh(DOCKER / "px4-sitl-entrypoint.sh", base | {"PX4_SIM_SPEED_FACTOR": real_time})
        assert p.returncode == 0, p.stderr
        assert not any(e.startswith("PX4_SIM_SPEED_FACTOR=") for e in printed(p.stdout, "env")), real_time
    for bad in ("0", "-1", "fast", "1.2.3", "."):
        p = run_sh(DOCKER / "px4-sitl-entrypoint.sh", base | {"PX4_SIM_SPEED_FACTOR": bad})
        assert p.returncode == 2 and "PX4_SIM_SPEED_FACTOR" in p.stderr, bad
    unresolvable = {"PX4_RESOLVE_TIMEOUT": "0"}
    p = run_sh(DOCKER / "px4-sitl-entrypoint.sh", base | unresolvable | {"PX4_OFFBOARD_HOST": "no-such-host.invalid"})
    assert p.returncode == 1 and "cannot resolve PX4_OFFBOARD_HOST" in p.stderr
    p = run_sh(DOCKER / "px4-sitl-entrypoint.sh", base | unresolvable | {"PX4_GCS_HOST": "no-such-host.invalid"})
    assert p.returncode == 0 and "warning" in p.stderr  # the GCS is optional
    assert not any(e.startswith("PX4_GCS_IP=") for e in printed(p.stdout, "env"))


@needs_sh
def test_ardupilot_entrypoint_starts_arducopter_like_sim_vehicle(tmp_path: Path) -> None:
    binary = fake_binary(tmp_path / "bin" / "arducopter")
    (tmp_path / "tmp").mkdir()
    env = {"ARDUPILOT_BIN": str(binary), "ARDUPILOT_DEFAULTS": "/opt/ardupilot/copter.parm",
           "TMPDIR": str(tmp_path / "tmp")}  # fmt: skip
    p = run_sh(DOCKER / "ardupilot-sitl-entrypoint.sh", env)
    assert p.returncode == 0, p.stderr
    cwd = Path(printed(p.stdout, "cwd")[0])
    assert cwd.parent == tmp_path / "tmp" and list(cwd.iterdir()) == []  # fresh: no eeprom.bin
    assert printed(p.stdout, "arg") == [
        "--model", "quad", "--speedup", "1", "--slave", "0", "--defaults", "/opt/ardupilot/copter.parm",
        "--sim-address=127.0.0.1", "-I0", "--home", "-35.363261,149.165230,584,353",
    ]  # fmt: skip

    p = run_sh(DOCKER / "ardupilot-sitl-entrypoint.sh",
               env | {"SITL_SPEEDUP": "5", "ARDUPILOT_PARAMS": "GUID_OPTIONS=8 SIM_WIND_SPD=0,SIM_WIND_DIR=-1.5e1 "},
               "--wipe")  # fmt: skip
    assert p.returncode == 0, p.stderr
    args, cwd = printed(p.stdout, "arg"), Path(printed(p.stdout, "cwd")[0])
    assert args[args.index("--speedup") + 1] == "5" and args[-1] == "--wipe"
    assert args[args.index("--defaults") + 1] == f"/opt/ardupilot/copter.parm,{cwd / 'extra.parm'}"
    assert (cwd / "extra.parm").read_text() == "GUID_OPTIONS 8\nSIM_WIND_SPD 0\nSIM_WIND_DIR -1.5e1\n"


@needs_sh
@pytest.mark.parametrize(
    ("var", "value"),
    [("ARDUPILOT_PARAMS", "GUID_OPTIONS"), ("ARDUPILOT_PARAMS", "guid_options=8"), ("ARDUPILOT_PARAMS", "X=;rm"),
     ("ARDUPILOT_PARAMS", "*"), ("SITL_SPEEDUP", "0"), ("SITL_SPEEDUP", "x")],
)  # fmt: skip
def test_ardupilot_entrypoint_rejects_bad_values_before_starting(tmp_path: Path, var: str, value: str) -> None:
    binary = fake_binary(tmp_path / "bin" / "arducopter")
    (tmp_path / "tmp").mkdir()
    p = run_sh(DOCKER / "ardupilot-sitl-entrypoint.sh",
               {"ARDUPILOT_BIN": str(binary), "TMPDIR": str(tmp_path / "tmp"), var: value})  # fmt: skip
    assert p.returncode == 2 and var in p.stderr and "arg=" not in p.stdout
    assert list((tmp_path / "tmp").iterdir()) == []  # nothing created


# --- Campaigns on a Dask cluster (docker/campaign.yaml) -----------------------------------------------------------

CAMPAIGN = ROOT / "docker" / "campaign.yaml"


def test_campaign_compose_file_has_a_scheduler_workers_and_the_client() -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DASK_", "CAMPAIGN_", "PVTOL_"))}
    p = subprocess.run([compose(), "-f", str(CAMPAIGN), "config", "--format", "json"], capture_output=True,
                       text=True, timeout=60, env={**env, "DASK_WORKERS": "3"})  # fmt: skip
    assert p.returncode == 0, p.stderr
    services = json.loads(p.stdout)["services"]
    assert set(services) == {"scheduler", "worker", "campaign"}
    assert services["scheduler"]["entrypoint"] == ["dask", "scheduler"]
    assert services["scheduler"]["environment"]["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] == "1"
    assert services["worker"]["deploy"]["replicas"] == 3
    assert "tcp://scheduler:8786" in services["worker"]["command"]
    assert "--scheduler=tcp://scheduler:8786" in services["campaign"]["command"]
