"""Brokers for the MQTT tests: a real mosquitto on a free port (started and stopped by the test), and amqtt."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from pvtol_mav.procs import free_port, start_child


def mosquitto_binary() -> str:
    exe = shutil.which("mosquitto") or ("/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None)
    if exe is None:
        pytest.fail("mosquitto is not installed (.ci/run installs it with apt-get install -y mosquitto)")
    return exe


@dataclass(frozen=True)
class Pki:
    """A test CA, a broker certificate for 127.0.0.1 and a client certificate it signed, and a CA that signed
    neither; PEM files made with the ``openssl`` command."""

    ca: Path
    server_cert: Path
    server_key: Path
    client_cert: Path
    client_key: Path
    other_ca: Path


def make_pki(d: Path) -> Pki:
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.fail("the openssl command is not installed (apt-get install -y openssl)")
    d.mkdir(parents=True, exist_ok=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def run(*args: str) -> None:
        subprocess.run([openssl, *args], cwd=d, check=True, capture_output=True)

    for ca in ("ca", "other-ca"):
        run("req", "-x509", *ec, "-keyout", f"{ca}.key", "-out", f"{ca}.crt", "-subj", f"/CN=pvtol-test-{ca}",
            "-days", "2", "-addext", "basicConstraints=critical,CA:TRUE", "-addext",
            "keyUsage=critical,keyCertSign,cRLSign")  # fmt: skip
    for who, usage in (("server", "serverAuth"), ("client", "clientAuth")):
        run("req", *ec, "-keyout", f"{who}.key", "-out", f"{who}.csr", "-subj", f"/CN=pvtol-test-{who}")
        (d / f"{who}.ext").write_text(
            "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
            f"extendedKeyUsage={usage}\nsubjectAltName=IP:127.0.0.1,DNS:localhost\n"
            "authorityKeyIdentifier=keyid\nsubjectKeyIdentifier=hash\n"
        )
        run("x509", "-req", "-in", f"{who}.csr", "-CA", "ca.crt", "-CAkey", "ca.key", "-CAcreateserial", "-out",
            f"{who}.crt", "-days", "2", "-extfile", f"{who}.ext")  # fmt: skip
    return Pki(d / "ca.crt", d / "server.crt", d / "server.key", d / "client.crt", d / "client.key", d / "other-ca.crt")


class Mosquitto:
    """A mosquitto on a free port of loopback; with ``tls``, a TLS listener that requires a client certificate
    signed by the test CA."""

    def __init__(self, tmp: Path, port: int | None = None, tls: Pki | None = None) -> None:
        self.port = port or free_port(socket.SOCK_STREAM)
        self.conf = tmp / f"mosquitto-{self.port}.conf"
        conf = f"listener {self.port} 127.0.0.1\nallow_anonymous true\npersistence false\n"
        if tls is not None:
            conf += (f"cafile {tls.ca}\ncertfile {tls.server_cert}\nkeyfile {tls.server_key}\n"
                     "require_certificate true\n")  # fmt: skip
            if os.geteuid() == 0:  # as root it would become the user "mosquitto", who cannot read pytest's tmp_path
                conf += "user root\n"
        self.conf.write_text(conf)
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.proc = start_child([mosquitto_binary(), "-c", str(self.conf)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)  # fmt: skip
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                return
            time.sleep(0.05)
        raise RuntimeError("mosquitto did not start")

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait(timeout=5)
            self.proc = None


@contextlib.contextmanager
def mosquitto(tmp: Path, tls: Pki | None = None) -> Iterator[Mosquitto]:
    m = Mosquitto(tmp, tls=tls)
    m.start()
    try:
        yield m
    finally:
        m.stop()
