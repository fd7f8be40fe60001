"""Flight logs: a CSV row per control tick, written by a background thread (the control path only enqueues), and
the MAVLink tlog path; ``read_trace`` reads a flight from that CSV, a MAVLink tlog (pymavlink) or a PX4 ULog
(pyulog), and ``plot_flight`` draws it like the chapter's Figs 2.3-2.5 and 2.8-2.10, with its phases and thrust."""

from __future__ import annotations

import bisect
import contextlib
import csv
import logging
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvtol_mav.extras import need
from pvtol_mav.link.batches import BatchWriter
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
    """``LOG_DIR/flight.csv`` and ``LOG_DIR/flight.tlog``. ``row`` is the flight's sink: it never touches disk;
    the rows are written in batches from a writer thread (``link/batches.py``)."""

    def __init__(self, directory: str | Path, max_queue: int = 100_000, flush_s: float = 0.2) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.dir / "flight.csv"
        self.tlog_path = self.dir / "flight.tlog"
        self.dropped = 0
        self.error: str | None = None  # the first write error (a full disk)
        self._max_queue = max_queue
        self._f: Any = None
        try:
            self._f = open(self.csv_path, "w", newline="")  # noqa: SIM115 - closed by the writer thread
            self._csv = csv.writer(self._f)
            self._csv.writerow(COLUMNS)
        except OSError as exc:
            self._failed(exc)
        self._writer: BatchWriter[list[Any]] = BatchWriter("csv-writer", self._write, self._close_file, flush_s)

    def row(self, tick: Tick, phase: str) -> None:
        st, sp = tick.state, tick.setpoint
        values = [
            st.t_s, phase, st.lat_m, st.v_lat_m_s, st.up_m, st.v_up_m_s, st.along_m, st.roll_rad, st.roll_rate_rad_s,
            st.pitch_rad, st.yaw_rad, tick.ref_lat_m, tick.ref_up_m, *tick.x, tick.u1, tick.u2, sp.roll_rad,
            sp.pitch_rad, sp.yaw_rad, sp.roll_rate_rad_s, sp.thrust, sp.collective,
        ]  # fmt: skip
        if self._writer.qsize() >= self._max_queue:  # the disk has stalled that long: rows are dropped, and counted
            self.dropped += 1
            return
        self._writer.put(values)

    def _write(self, items: list[list[Any]]) -> None:
        if self.error is not None:
            self.dropped += len(items)
            return
        try:
            self._csv.writerows([f"{v:.6g}" if isinstance(v, float) else v for v in item] for item in items)
        except OSError as exc:
            self._failed(exc)

    def _close_file(self) -> None:
        if self._f is None:
            return
        try:
            self._f.close()
        except OSError as exc:  # the buffered rows could not be written either
            self._failed(exc)

    def _failed(self, exc: OSError) -> None:
        if self.error is None:  # said once: the flight goes on, the log stops
            self.error = f"{self.csv_path}: {exc.strerror or exc}"
            log.error("flight log: %s; the CSV stops here", self.error)

    def close(self) -> None:
        self._writer.close(5.0)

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


# PX4's vehicle_status.nav_state (uORB), for a ULog's phases
PX4_NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO.MISSION", 4: "AUTO.LOITER", 5: "AUTO.RTL",
                  10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD", 15: "STABILIZED", 17: "AUTO.TAKEOFF",
                  18: "AUTO.LAND", 19: "AUTO.FOLLOW", 20: "AUTO.PRECLAND", 21: "ORBIT"}  # fmt: skip
# MAV_LANDED_STATE (EXTENDED_SYS_STATE)
LANDED_STATES = {1: "on ground", 2: "in air", 3: "take-off", 4: "landing"}
ULOG_MAGIC = b"ULog\x01\x12\x35"


@dataclass
class Series:
    """One quantity against vehicle time [s]."""

    t: list[float]
    v: list[float]

    def at(self, t: float) -> float | None:
        """The last value at or before ``t`` (None before the first)."""
        i = bisect.bisect_right(self.t, t) - 1
        return self.v[i] if i >= 0 else None


@dataclass
class FlightTrace:
    """What ``plot`` draws, from the service's CSV, a MAVLink tlog or a PX4 ULog. ``series``: ``up`` and ``lat``
    [m] (the plane's axes, from the take-off point), ``roll_deg``, and where the log has them ``ref_up``,
    ``ref_lat``, ``sp_roll_deg``, ``thrust`` (the setpoint sent, 0-1), ``autopilot_thrust``; ``phases``: (start,
    end, name) in vehicle time [s]; ``landed_s``: when the autopilot said landed after being in the air."""

    source: str
    path: Path
    series: dict[str, Series]
    phases: list[tuple[float, float, str]] = field(default_factory=list)
    landed_s: float | None = None


def log_kind(path: str | Path) -> tuple[str, Path]:
    """``("csv" | "tlog" | "ulog", file)`` of a log directory (its flight.csv, else its flight.tlog) or file, by
    its content first (a ULog's magic, a tlog's MAVLink start byte after its 8-byte time stamp), then its name."""
    p = Path(path)
    if p.is_dir():
        for name in ("flight.csv", "flight.tlog"):
            if (p / name).is_file():
                p = p / name
                break
        else:
            raise ValueError(f"{p}: no flight.csv or flight.tlog in this directory")
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise ValueError(f"cannot read {p}: {exc.strerror or exc}") from exc
    if head.startswith(ULOG_MAGIC):
        return "ulog", p
    if head.startswith(b"t_s,"):
        return "csv", p
    if len(head) > 8 and head[8] in (0xFD, 0xFE):  # a frame's start after its big-endian time stamp [us]
        return "tlog", p
    if p.suffix.lower() == ".csv":
        return "csv", p
    if p.suffix.lower() in (".tlog", ".mavlink"):
        return "tlog", p
    if p.suffix.lower() == ".ulg":
        return "ulog", p
    raise ValueError(f"{p}: neither the service's CSV, a MAVLink tlog nor a PX4 ULog")


def read_trace(path: str | Path) -> FlightTrace:
    """The flight in the log at ``path`` (see :func:`log_kind`), for :func:`pvtol_mav.figures.plot_trace`."""
    kind, p = log_kind(path)
    if kind == "ulog":
        return _ulog_trace(p)
    if kind == "tlog":
        return _tlog_trace(p)
    return _csv_trace(p)


def _runs(t: list[float], names: list[str]) -> list[tuple[float, float, str]]:
    """Contiguous runs of the same name: (start, end, name); each ends where the next starts."""
    out: list[tuple[float, float, str]] = []
    for ti, name in zip(t, names, strict=True):
        if out and out[-1][2] == name:
            continue
        if out:
            out[-1] = (out[-1][0], ti, out[-1][2])
        out.append((ti, ti, name))
    if out:
        out[-1] = (out[-1][0], t[-1], out[-1][2])
    return out


def _csv_trace(p: Path) -> FlightTrace:
    d = read_log(p)
    t = d["t_s"]
    deg = 180.0 / math.pi
    series = {
        "up": Series(t, d["up_m"]), "ref_up": Series(t, d["ref_up_m"]), "lat": Series(t, d["lat_m"]),
        "ref_lat": Series(t, d["ref_lat_m"]), "roll_deg": Series(t, [v * deg for v in d["roll_rad"]]),
        "sp_roll_deg": Series(t, [v * deg for v in d["sp_roll_rad"]]), "thrust": Series(t, d["sp_thrust"]),
    }  # fmt: skip
    trace = FlightTrace("CSV", p, series, _runs(t, d["phase"]))
    tlog = p.with_name("flight.tlog")
    if tlog.is_file():  # the autopilot's own word on landing, beside the service's
        with contextlib.suppress(Exception):
            from_tlog = _tlog_trace(tlog)
            trace.landed_s = from_tlog.landed_s
            if "autopilot_thrust" in from_tlog.series:  # over the CSV's span (the tlog's starts at boot)
                ap = from_tlog.series["autopilot_thrust"]
                keep = [i for i, ti in enumerate(ap.t) if t[0] <= ti <= t[-1]]
                trace.series["autopilot_thrust"] = Series([ap.t[i] for i in keep], [ap.v[i] for i in keep])
    return trace


def _landed_after_flight(t: list[float], landed: list[bool]) -> float | None:
    flew = False
    for ti, on_ground in zip(t, landed, strict=True):
        flew = flew or not on_ground
        if flew and on_ground:
            return ti
    return None


def _plane_series(t: list[float], ned: list[tuple[float, float, float]], yaw: Series, t_anchor: float | None,
                  ) -> tuple[Series, Series]:  # fmt: skip
    """Up and lateral [m] in the plane through the vehicle's position and heading at ``t_anchor`` (arming)."""
    from pvtol_mav.offboard.frames import PlaneFrame

    if not t:
        return Series([], []), Series([], [])
    i = max(0, bisect.bisect_right(t, t_anchor) - 1) if t_anchor is not None else 0
    n0, e0, d0 = ned[i]
    frame = PlaneFrame(n0, e0, d0, yaw.at(t[i]) or (yaw.v[0] if yaw.v else 0.0))
    return (Series(t, [frame.up_m(d) for _, _, d in ned]),
            Series(t, [frame.lateral_m(n, e) for n, e, _ in ned]))  # fmt: skip


def _roll_of(q: Sequence[float]) -> float:
    w, x, y, z = (float(v) for v in q[:4])
    return math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


def _tlog_trace(p: Path) -> FlightTrace:
    from pymavlink import mavutil

    try:
        mlog = mavutil.mavlink_connection(str(p), notimestamps=False, robust_parsing=True)
    except Exception as exc:
        raise ValueError(f"{p}: not a readable tlog ({exc})") from exc
    vehicle: tuple[int, int] | None = None
    now = 0.0
    c: dict[str, list[Any]] = defaultdict(list)  # the columns, by name
    mode, armed, landed_state = "", False, 0
    t_armed: float | None = None
    deg = 180.0 / math.pi
    try:
        while (msg := mlog.recv_match()) is not None:
            kind = msg.get_type()
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if kind == "HEARTBEAT" and vehicle is None and msg.type != 6 and msg.autopilot != 8:
                vehicle = src  # the first autopilot HEARTBEAT (not a GCS's, not a companion's)
            ours = src == vehicle
            if ours and getattr(msg, "time_boot_ms", None):
                now = msg.time_boot_ms / 1e3
            if kind == "LOCAL_POSITION_NED" and ours:
                c["pos_t"].append(now)
                c["ned"].append((msg.x, msg.y, msg.z))
            elif kind == "ATTITUDE" and ours:
                c["att_t"].append(now)
                c["roll"].append(msg.roll * deg)
                c["yaw"].append(msg.yaw)
            elif kind == "SET_ATTITUDE_TARGET" and not ours:
                c["sp_t"].append(msg.time_boot_ms / 1e3 if msg.time_boot_ms else now)
                c["sp_roll"].append(_roll_of(msg.q) * deg)
                c["sp_thrust"].append(msg.thrust)
            elif kind == "ATTITUDE_TARGET" and ours:
                c["ap_t"].append(now)
                c["ap_thrust"].append(msg.thrust)
            elif kind in ("HEARTBEAT", "EXTENDED_SYS_STATE") and ours:
                if kind == "HEARTBEAT":
                    mode, armed = mavutil.mode_string_v10(msg), bool(msg.base_mode & 128)
                    if armed and t_armed is None:
                        t_armed = now
                else:
                    landed_state = msg.landed_state
                    c["landed_t"].append(now)
                    c["landed"].append(landed_state == 1)
                where = LANDED_STATES.get(landed_state, "")
                c["states"].append(f"{mode}: {where}" if armed and where else mode if armed else f"{mode}, disarmed")
                c["state_t"].append(now)
    except Exception as exc:
        raise ValueError(f"{p}: not a readable tlog ({exc})") from exc
    pos_t, states = c["pos_t"], c["states"]
    if not pos_t:
        raise ValueError(f"{p}: no LOCAL_POSITION_NED from an autopilot in this tlog")
    up, lat = _plane_series(pos_t, c["ned"], Series(c["att_t"], c["yaw"]), t_armed)
    series = {"up": up, "lat": lat, "roll_deg": Series(c["att_t"], c["roll"])}
    if c["sp_t"]:
        series["sp_roll_deg"] = Series(c["sp_t"], c["sp_roll"])
        series["thrust"] = Series(c["sp_t"], c["sp_thrust"])
    if c["ap_t"]:
        series["autopilot_thrust"] = Series(c["ap_t"], c["ap_thrust"])
    phases = _runs([max(t, pos_t[0]) for t in c["state_t"]] + [pos_t[-1]], [*states, states[-1]]) if states else []
    return FlightTrace("tlog", p, series, phases, _landed_after_flight(c["landed_t"], c["landed"]))


def _ulog_trace(p: Path) -> FlightTrace:
    try:
        from pyulog import ULog
    except ImportError as exc:
        raise ValueError(f"{p} is a PX4 ULog: reading it needs pyulog (pip install pyulog)") from exc
    topics = ["vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_status",
              "vehicle_land_detected"]  # fmt: skip
    try:
        ulog = ULog(str(p), topics)
    except Exception as exc:
        raise ValueError(f"{p}: not a readable ULog ({exc})") from exc
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    if "vehicle_local_position" not in data:
        raise ValueError(f"{p}: no vehicle_local_position in this ULog")

    def times(d: Mapping[str, Any]) -> list[float]:
        return [float(v) / 1e6 for v in d["timestamp"]]

    deg = 180.0 / math.pi
    lp = data["vehicle_local_position"]
    pos_t = times(lp)
    ned = list(zip(map(float, lp["x"]), map(float, lp["y"]), map(float, lp["z"]), strict=True))
    att = data.get("vehicle_attitude")
    att_t, yaw, roll = [], [], []
    if att is not None:
        att_t = times(att)
        qs = list(zip(*(att[f"q[{i}]"] for i in range(4)), strict=True))
        roll = [_roll_of(q) * deg for q in qs]
        yaw = [math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)) for w, x, y, z in qs]
    st = data.get("vehicle_status")
    t_armed = None
    phases: list[tuple[float, float, str]] = []
    if st is not None:
        st_t = times(st)
        armed = [int(a) == 2 for a in st["arming_state"]]
        t_armed = next((t for t, a in zip(st_t, armed, strict=True) if a), None)
        names = [PX4_NAV_STATES.get(int(n), f"nav_state {int(n)}") + ("" if a else ", disarmed")
                 for n, a in zip(st["nav_state"], armed, strict=True)]  # fmt: skip
        phases = _runs([max(t, pos_t[0]) for t in st_t] + [pos_t[-1]], [*names, names[-1]])
    up, lat = _plane_series(pos_t, ned, Series(att_t, yaw), t_armed)
    series = {"up": up, "lat": lat, "roll_deg": Series(att_t, roll)}
    sp = data.get("vehicle_attitude_setpoint")
    if sp is not None:
        sp_t = times(sp)
        series["thrust"] = Series(sp_t, [-float(v) for v in sp["thrust_body[2]"]])
        if "q_d[0]" in sp:
            series["sp_roll_deg"] = Series(sp_t, [_roll_of(q) * deg for q in zip(*(sp[f"q_d[{i}]"] for i in range(4)),
                                                                                  strict=True)])  # fmt: skip
    ld = data.get("vehicle_land_detected")
    landed_s = _landed_after_flight(times(ld), [bool(v) for v in ld["landed"]]) if ld is not None else None
    return FlightTrace("ULog", p, series, phases, landed_s)


def plot_flight(log_path: str | Path, out: str | Path | None = None, title: str = "pvtol-mav flight") -> Path:
    """Draw the flight in ``log_path`` (a log directory, the service's CSV, a tlog or a ULog) into ``out``
    (default: flight.png beside a CSV, the log's name and .png beside a tlog or ULog: flight.tlog.png)."""
    need("matplotlib", "plot", "a figure of the flight")
    from pvtol_mav.figures import plot_trace

    trace = read_trace(log_path)
    if out is None:
        out = trace.path.with_name("flight.png" if trace.source == "CSV" else trace.path.name + ".png")
    return plot_trace(trace, out, title=f"{title} ({trace.source}: {trace.path.name})")
