"""Flight logs: a CSV row per control tick, written by a background thread (the control path only enqueues), and
the MAVLink tlog path; ``plot_flight`` draws a log like the chapter's Figs 2.3-2.5 and 2.8-2.10."""

from __future__ import annotations

import csv
import logging
import queue
import threading
from pathlib import Path
from typing import Any

from pvtol_mav.offboard.controller import Tick

log = logging.getLogger(__name__)

COLUMNS = [
    "t_s", "phase", "lat_m", "v_lat_m_s", "up_m", "v_up_m_s", "along_m", "roll_rad", "roll_rate_rad_s", "pitch_rad",
    "yaw_rad", "ref_lat_m", "ref_up_m", "x", "x_dot", "y", "y_dot", "phi", "phi_dot", "u1", "u2", "sp_roll_rad",
    "sp_pitch_rad", "sp_yaw_rad", "sp_roll_rate_rad_s", "sp_thrust", "sp_collective",
]  # fmt: skip


def log_directory(path: str | Path, option: str = "--log") -> Path:
    """``path`` as a directory the logs can go to, created if need be; a clear error when it cannot be one (a file,
    ``/dev/null``, no permission), before anything is started."""
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise ValueError(f"{option} {d}: not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{option} {d}: cannot be created ({exc.strerror or exc})") from exc
    return d


class FlightLog:
    """``LOG_DIR/flight.csv`` and ``LOG_DIR/flight.tlog``. ``row`` is the flight's sink: it never touches disk."""

    def __init__(self, directory: str | Path, max_queue: int = 100_000) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.dir / "flight.csv"
        self.tlog_path = self.dir / "flight.tlog"
        self.dropped = 0
        self.error: str | None = None  # the first write error (a full disk)
        self._q: queue.Queue[list[Any] | None] = queue.Queue(max_queue)
        self._t = threading.Thread(target=self._run, name="csv-writer", daemon=True)
        self._t.start()

    def row(self, tick: Tick, phase: str) -> None:
        st, sp = tick.state, tick.setpoint
        values = [
            st.t_s, phase, st.lat_m, st.v_lat_m_s, st.up_m, st.v_up_m_s, st.along_m, st.roll_rad, st.roll_rate_rad_s,
            st.pitch_rad, st.yaw_rad, tick.ref_lat_m, tick.ref_up_m, *tick.x, tick.u1, tick.u2, sp.roll_rad,
            sp.pitch_rad, sp.yaw_rad, sp.roll_rate_rad_s, sp.thrust, sp.collective,
        ]  # fmt: skip
        try:
            self._q.put_nowait(values)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        f = None
        try:
            f = open(self.csv_path, "w", newline="")  # noqa: SIM115 - closed below, whatever the disk does
            w = csv.writer(f)
            w.writerow(COLUMNS)
        except OSError as exc:
            self._failed(exc)
        while (item := self._q.get()) is not None:
            if self.error is not None:
                self.dropped += 1
                continue
            try:
                w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in item])
            except OSError as exc:
                self._failed(exc)
        if f is not None:
            try:
                f.close()
            except OSError as exc:  # the buffered rows could not be written either
                self._failed(exc)

    def _failed(self, exc: OSError) -> None:
        if self.error is None:  # said once: the flight goes on, the log stops
            self.error = f"{self.csv_path}: {exc.strerror or exc}"
            log.error("flight log: %s; the CSV stops here", self.error)

    def close(self) -> None:
        self._q.put(None)
        self._t.join(timeout=5.0)

    def problems(self) -> list[str]:
        """What went wrong with the log, for the flight report (after :meth:`close`)."""
        if self.error:
            return [f"log not complete: {self.error} ({self.dropped} rows lost)"]
        return [f"CSV log dropped {self.dropped} rows (writer too slow)"] if self.dropped else []


def read_log(path: str | Path) -> dict[str, list[Any]]:
    p = Path(path)
    if p.is_dir():
        p = p / "flight.csv"
    with open(p, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{p}: no control ticks in the log")
    out: dict[str, list[Any]] = {k: [] for k in rows[0]}
    for r in rows:
        for k, v in r.items():
            out[k].append(v if k == "phase" else float(v))
    return out


def plot_flight(log_path: str | Path, out: str | Path | None = None, title: str = "pvtol-mav flight") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = read_log(log_path)
    t0 = d["t_s"][0]
    t = [v - t0 for v in d["t_s"]]
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(t, d["up_m"], label="altitude")
    ax[0].plot(t, d["ref_up_m"], "k--", lw=1, label="reference")
    ax[0].set_ylabel("altitude [m]")
    ax[1].plot(t, d["lat_m"], label="lateral")
    ax[1].plot(t, d["ref_lat_m"], "k--", lw=1, label="reference")
    ax[1].set_ylabel("lateral [m]")
    ax[2].plot(t, [v * 57.29578 for v in d["roll_rad"]], label="roll")
    ax[2].plot(t, [v * 57.29578 for v in d["sp_roll_rad"]], lw=0.8, alpha=0.7, label="roll setpoint")
    ax[2].set_ylabel("roll [deg]")
    ax[2].set_xlabel("time since arming [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    target = Path(out) if out else (Path(log_path) if Path(log_path).is_dir() else Path(log_path).parent) / "flight.png"
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target
