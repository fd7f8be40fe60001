"""What the law's design needs, identified from one flight's MAVLink tlog (``pvtol-mav tune --from-log``).

From the service's SET_ATTITUDE_TARGET (what it asked, stamped with the vehicle time of the position sample it
answers) and the autopilot's ATTITUDE, LOCAL_POSITION_NED, HEARTBEAT and EXTENDED_SYS_STATE, over the airborne
span (armed and in the air, and off the ground: ``flying_span``):

- the roll response: a first order plus dead time, ``tau phi' = phi_sp(t - theta) - phi`` (plus a constant roll
  offset), fitted by least squares to the measured roll. ``theta`` is the delay from the measurement a setpoint
  answers to the attitude's response: the link's round trip, the service's computation and the inner loop's own
  dead time; ``tau`` its time constant (bandwidth ``1 / (2 pi tau)``);
- the hover thrust: the median thrust sent while the vehicle hovers still (speeds and roll small); on ArduCopter
  with GUID_OPTIONS bit 3 clear (its default, 0) the setpoints' thrust is a climb rate (0.5: hold), so its own
  MOT_THST_HOVER (both read by the service, PARAM_VALUE in the tlog) stands in for it;
- the estimate's noise: the high-pass residual (second difference) of the horizontal positions and velocities of
  LOCAL_POSITION_NED, robustly (median absolute deviation), as the std of a white noise on each sample;
- the control period: the median interval of the setpoints.

``sitl_roll_response`` fits the same model to the built-in SITL's own inner loop (PX4's on its SIH quad) for an
attitude gain; ``sitl_att_p_for`` finds the gain whose response has a flight's ``tau``, and its dead time, which
taken from ``theta`` leaves the link's round trip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20.common import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_LANDED_STATE_IN_AIR

if TYPE_CHECKING:
    from pvtol_mav.batch.tuning.objective import Conditions

TRIM_S = 0.5  # the airborne span's ends left out (take-off and touchdown)
# flying: the airborne span narrowed to where the height above the take-off point is at least this fraction of
# the flight's (95th percentile) height, at least FLYING_MIN_M: an autopilot's landed detection lags the
# touchdown (ArduCopter's EXTENDED_SYS_STATE said "in air" ~2 s after it), and a roll on the ground does not
# answer the setpoints
FLYING_FRACTION = 0.25
FLYING_MIN_M = 0.02
STILL_SPEED_M_S = (0.2, 0.1)  # hovering still: horizontal and vertical speed below these
STILL_ROLL_RAD = math.radians(3.0)
FIT_DT_S = 0.001
DELAYS_S = np.arange(0.0, 0.5, 0.002)
OUTLIER_MAD = 4.0  # the roll fit's samples left out: residuals beyond this many robust standard deviations
OUTLIER_PASSES = 3
TAUS_S = np.geomspace(0.01, 1.0, 100)


class IdentifyError(ValueError):
    """A tlog that does not hold what the identification needs; the message says what is missing."""


@dataclass
class FlightData:
    """The tlog's series on the vehicle's clock [s]: setpoints, attitude, position and velocity (NED), and the
    airborne span."""

    sp_t: np.ndarray
    sp_roll: np.ndarray
    sp_thrust: np.ndarray
    att_t: np.ndarray
    roll: np.ndarray
    pos_t: np.ndarray
    ned: np.ndarray  # (n, 3)
    vel: np.ndarray  # (n, 3)
    airborne: tuple[float, float]
    autopilot: int = 0  # the vehicle's HEARTBEAT autopilot (MAV_AUTOPILOT)
    params: dict[str, float] = field(default_factory=dict)  # its PARAM_VALUEs in the tlog, the last of each


@dataclass
class RollFit:
    delay_s: float
    tau_s: float
    offset_rad: float
    r2: float
    t: np.ndarray = field(repr=False)  # the attitude samples in the span [s]
    measured: np.ndarray = field(repr=False)  # roll [rad]
    model: np.ndarray = field(repr=False)
    setpoint: np.ndarray = field(repr=False)  # the setpoint held at t
    sp_t: np.ndarray = field(repr=False)  # the setpoints fitted from [s]
    sp: np.ndarray = field(repr=False)
    used: np.ndarray | None = field(default=None, repr=False)  # the samples of t fitted (the rest: outliers)

    @property
    def fitted(self) -> np.ndarray:
        """Which samples of ``t`` the fit used (all but the outliers)."""
        return np.ones(len(self.t), dtype=bool) if self.used is None else self.used

    @property
    def bandwidth_hz(self) -> float:
        return 1.0 / (2.0 * math.pi * self.tau_s)


@dataclass
class Identification:
    source: str
    roll: RollFit
    hover_thrust: float  # NaN: not identified (ArduCopter's climb-rate thrust without its MOT_THST_HOVER)
    hover_samples: int
    noise_pos_m: float
    noise_vel_m_s: float
    period_s: float
    airborne_s: float
    sitl: SitlMatch | None = None
    hover_from: str = ""  # where the hover thrust comes from when not from the setpoints sent
    climb_rate: bool = False  # the thrust sent was a climb rate (ArduCopter, GUID_OPTIONS 0): its altitude loop flew

    @property
    def hover_known(self) -> bool:
        return math.isfinite(self.hover_thrust)

    def rows(self) -> list[tuple[str, str, str]]:
        """(quantity, value, how) for the table."""
        r = self.roll
        return [
            ("airborne span", f"{self.airborne_s:.1f} s", "armed, EXTENDED_SYS_STATE in air, off the ground"),
            ("control period", f"{self.period_s * 1e3:.1f} ms", "median SET_ATTITUDE_TARGET interval"),
            ("roll delay theta", f"{r.delay_s * 1e3:.1f} ms", "setpoint to ATTITUDE, first order + dead time"),
            ("roll time constant tau", f"{r.tau_s * 1e3:.1f} ms", f"bandwidth {r.bandwidth_hz:.2f} Hz"),
            ("roll fit R^2", f"{r.r2:.3f}",
             f"{int(r.fitted.sum())} of {len(r.t)} ATTITUDE samples (the rest beyond {OUTLIER_MAD:g} MAD), offset "
             f"{math.degrees(r.offset_rad):.2f} deg"),
            ("hover thrust", f"{self.hover_thrust:.3f}" if self.hover_known else "-",
             self.hover_from or f"median of {self.hover_samples} setpoints hovering still"),
            ("position noise", f"{self.noise_pos_m * 1e3:.2f} mm", "LOCAL_POSITION_NED N, E: 2nd-difference MAD"),
            ("velocity noise", f"{self.noise_vel_m_s * 1e3:.1f} mm/s", "LOCAL_POSITION_NED vN, vE: the same"),
        ] + ([] if (m := self.sitl) is None else [
            ("SITL attitude gain", f"{m.att_p:.2f} 1/s",
             f"built-in PX4 inner loop replaying the flight, R^2 {m.r2:.3f}"),
            ("SITL link latency", f"{m.latency_s * 1e3:.1f} ms", f"one way: half the {m.round_trip_s * 1e3:.0f} ms "
             "round trip before that loop"),
        ])  # fmt: skip

    def table(self) -> str:
        rows = [("quantity", "value", "from"), *self.rows()]
        w = [max(len(r[i]) for r in rows) for i in range(3)]
        lines = [" | ".join(c.ljust(w[i]) for i, c in enumerate(r)).rstrip() for r in rows]
        lines.insert(1, "-+-".join("-" * x for x in w))
        return "\n".join(lines)

    def summary(self) -> dict[str, Any]:
        r = self.roll
        return {"source": self.source, "delay_s": r.delay_s, "tau_s": r.tau_s, "bandwidth_hz": r.bandwidth_hz,
                "roll_offset_rad": r.offset_rad, "fit_r2": r.r2,
                "fit_samples": int(r.fitted.sum()), "fit_outliers": int((~r.fitted).sum()),
                "hover_thrust": self.hover_thrust if self.hover_known else None, "hover_from": self.hover_from,
                "climb_rate_thrust": self.climb_rate,
                "noise_pos_m": self.noise_pos_m, "noise_vel_m_s": self.noise_vel_m_s, "period_s": self.period_s,
                "airborne_s": self.airborne_s,
                "sitl": None if (m := self.sitl) is None else {"inner_att_p": m.att_p, "latency_s": m.latency_s,
                                                                "replay_r2": m.r2}}  # fmt: skip


def _roll_of(q: Any) -> float:
    w, x, y, z = (float(v) for v in q[:4])
    return math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


def read_flight(path: str | Path) -> FlightData:
    """The series of one flight's tlog (the first autopilot's messages, the setpoints sent to it)."""
    from pymavlink import mavutil

    p = Path(path)
    try:
        mlog = mavutil.mavlink_connection(str(p), notimestamps=False, robust_parsing=True)
    except Exception as exc:
        raise IdentifyError(f"{p}: not a readable tlog ({exc})") from exc
    vehicle: tuple[int, int] | None = None
    c: dict[str, list[Any]] = {k: [] for k in ("sp_t", "sp_roll", "sp_thrust", "att_t", "roll", "pos_t", "ned",
                                                 "vel", "air_t", "air")}  # fmt: skip
    now, armed, landed, autopilot = 0.0, False, 0, 0
    params: dict[str, float] = {}
    try:
        while (msg := mlog.recv_match()) is not None:
            kind = msg.get_type()
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if kind == "HEARTBEAT" and vehicle is None and msg.type != 6 and msg.autopilot != 8:
                vehicle, autopilot = src, int(msg.autopilot)
            ours = src == vehicle
            if ours and getattr(msg, "time_boot_ms", None):
                now = msg.time_boot_ms / 1e3
            if kind == "SET_ATTITUDE_TARGET" and not ours and vehicle is not None:
                c["sp_t"].append(msg.time_boot_ms / 1e3 if msg.time_boot_ms else now)
                c["sp_roll"].append(_roll_of(msg.q))
                c["sp_thrust"].append(msg.thrust)
            elif not ours:
                continue
            elif kind == "PARAM_VALUE":
                params[str(msg.param_id)] = float(msg.param_value)
            elif kind == "ATTITUDE":
                c["att_t"].append(now)
                c["roll"].append(msg.roll)
            elif kind == "LOCAL_POSITION_NED":
                c["pos_t"].append(now)
                c["ned"].append((msg.x, msg.y, msg.z))
                c["vel"].append((msg.vx, msg.vy, msg.vz))
            elif kind in ("HEARTBEAT", "EXTENDED_SYS_STATE"):
                if kind == "HEARTBEAT":
                    armed = bool(msg.base_mode & 128)
                else:
                    landed = msg.landed_state
                c["air_t"].append(now)
                c["air"].append(armed and landed == MAV_LANDED_STATE_IN_AIR)
    except Exception as exc:
        raise IdentifyError(f"{p}: not a readable tlog ({exc})") from exc
    for key, what in (("sp_t", "SET_ATTITUDE_TARGET from the service"), ("att_t", "ATTITUDE"),
                      ("pos_t", "LOCAL_POSITION_NED")):  # fmt: skip
        if len(c[key]) < 20:
            raise IdentifyError(f"{p}: too few {what} messages ({len(c[key])}) for an identification")
    spans = [t for t, a in zip(c["air_t"], c["air"], strict=True) if a]
    if not spans:
        raise IdentifyError(f"{p}: the vehicle is never armed and in the air (HEARTBEAT, EXTENDED_SYS_STATE)")
    a = {k: np.asarray(c[k], dtype=float) for k in ("sp_t", "sp_roll", "sp_thrust", "att_t", "roll", "pos_t", "ned",
                                                     "vel")}  # fmt: skip
    return FlightData(a["sp_t"], a["sp_roll"], a["sp_thrust"], a["att_t"], a["roll"], a["pos_t"], a["ned"], a["vel"],
                      (min(spans), max(spans)), autopilot, params)  # fmt: skip


def fit_roll(sp_t: np.ndarray, sp: np.ndarray, t: np.ndarray, y: np.ndarray, warmup_s: float = 1.0,
             outlier_mad: float | None = OUTLIER_MAD) -> RollFit:  # fmt: skip
    """The first order plus dead time from the setpoint (held from each ``sp_t``) to the roll ``y`` sampled at
    ``t``: a grid over the delay and the time constant, then Nelder-Mead from the best point; the roll's constant
    offset is fitted too. The first ``warmup_s`` after the first setpoint are the model's transient, not fitted.
    ``outlier_mad``: the fit is then made again without the samples whose residual is beyond that many robust
    standard deviations (median absolute deviation) of all the residuals, until the samples left stay the same
    (at most ``OUTLIER_PASSES`` times): a roll the setpoints did not ask for (a take-off's leap off the ground, a
    gust) is not the loop's answer."""
    from scipy.optimize import minimize
    from scipy.signal import lfilter

    order = np.argsort(sp_t, kind="stable")
    sp_t, sp = sp_t[order], sp[order]
    grid = np.arange(sp_t[0], t[-1] + FIT_DT_S, FIT_DT_S)
    u = sp[np.clip(np.searchsorted(sp_t, grid, side="right") - 1, 0, len(sp) - 1)]  # zero-order hold
    keep = t >= sp_t[0] + warmup_s
    t, y = t[keep], y[keep]
    if len(t) < 20:
        raise IdentifyError(f"too few attitude samples to fit the roll response ({len(t)})")

    def response(tau: float) -> np.ndarray:
        a = math.exp(-FIT_DT_S / tau)
        out: np.ndarray = np.asarray(lfilter([1.0 - a], [1.0, -a], u - u[0])) + u[0]
        return out

    def solve(tt: np.ndarray, yy: np.ndarray) -> tuple[float, float]:
        total = float(np.sum((yy - yy.mean()) ** 2)) or 1e-12

        def sse(theta: np.ndarray, m: np.ndarray) -> np.ndarray:
            mm = np.interp((tt[None, :] - theta[:, None]).ravel(), grid, m).reshape(len(theta), len(tt))
            r = yy[None, :] - mm
            r -= r.mean(axis=1, keepdims=True)
            return np.asarray(np.sum(r * r, axis=1))

        best = (math.inf, 0.0, 0.1)
        for tau in TAUS_S:
            e = sse(DELAYS_S, response(float(tau)))
            k = int(np.argmin(e))
            if e[k] < best[0]:
                best = (float(e[k]), float(DELAYS_S[k]), float(tau))

        def cost(x: np.ndarray) -> float:
            theta, log_tau = float(x[0]), float(x[1])
            if not 0.0 <= theta <= DELAYS_S[-1] or not -5.5 <= log_tau <= 0.5:
                return math.inf
            return float(sse(np.array([theta]), response(math.exp(log_tau)))[0])

        res = minimize(cost, np.array([best[1], math.log(best[2])]), method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-12 * total, "maxiter": 200})  # fmt: skip
        return (float(res.x[0]), math.exp(float(res.x[1]))) if res.fun <= best[0] else (best[1], best[2])

    used = np.ones(len(t), dtype=bool)
    theta, tau = solve(t, y)
    for _ in range(OUTLIER_PASSES if outlier_mad is not None else 0):
        m = np.interp(t - theta, grid, response(tau))
        r = y - m - float(np.mean((y - m)[used]))
        scale = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        again = np.abs(r - np.median(r)) <= (outlier_mad or 0.0) * max(scale, 1e-12)
        if again.sum() < 20 or np.array_equal(again, used):
            break
        used = again
        theta, tau = solve(t[used], y[used])
    m = np.interp(t - theta, grid, response(tau))
    offset = float(np.mean((y - m)[used]))
    yu = y[used]
    r2 = 1.0 - float(np.sum((yu - m[used] - offset) ** 2)) / (float(np.sum((yu - yu.mean()) ** 2)) or 1e-12)
    held = sp[np.clip(np.searchsorted(sp_t, t, side="right") - 1, 0, len(sp) - 1)]
    return RollFit(theta, tau, offset, r2, t, y, m + offset, held, sp_t, sp, used)


def _white_std(x: np.ndarray) -> float:
    """The std of a white noise on ``x`` from its second difference (var 6 sigma^2), robustly (MAD)."""
    if len(x) < 5:
        return math.nan
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def flying_span(f: FlightData) -> tuple[float, float]:
    """The airborne span narrowed to where the vehicle is off the ground: from the first to the last position
    sample in it whose height above the take-off point is at least ``FLYING_FRACTION`` of the span's
    95th-percentile height and ``FLYING_MIN_M``; the airborne span itself when no sample is that high. The take-off
    point: the lowest position in the 10 s before the span (an autopilot
    may say "in air" once the climb began), else the span's first."""
    a0, a1 = f.airborne
    inside = (f.pos_t >= a0) & (f.pos_t <= a1)
    if not inside.any():
        return f.airborne
    before = (f.pos_t < a0) & (f.pos_t >= a0 - 10.0)
    ground = float(np.max(f.ned[before, 2])) if before.any() else float(f.ned[inside, 2][0])
    height = ground - f.ned[inside, 2]
    high = np.flatnonzero(height >= max(FLYING_MIN_M, FLYING_FRACTION * float(np.percentile(height, 95))))
    if not len(high):
        return f.airborne
    t = f.pos_t[inside]
    return float(t[high[0]]), float(t[high[-1]])


def climb_rate_thrust(f: FlightData) -> bool:
    """Whether the setpoints' thrust was a climb rate: ArduCopter (MAV_AUTOPILOT_ARDUPILOTMEGA) with GUID_OPTIONS
    in the tlog and its bit 3 ("use SET_ATTITUDE_TARGET's thrust as a thrust") clear."""
    guid = f.params.get("GUID_OPTIONS")
    return f.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA and guid is not None and not int(guid) & 8


def identify(path: str | Path, sitl: bool = True) -> Identification:
    """The roll response, hover thrust, noise and period of the flight in the tlog ``path`` (module docstring);
    ``sitl``: and the built-in SITL's inner loop and link latency that replay its roll (``match_sitl``)."""
    return identify_flight(read_flight(path), str(path), sitl)


def identify_flight(f: FlightData, path: str, sitl: bool = True) -> Identification:
    """``identify`` on a flight's series already read (``path`` names it in the messages)."""
    fly0, fly1 = flying_span(f)
    t0, t1 = fly0 + TRIM_S, fly1 - TRIM_S
    if t1 - t0 < 5.0:
        raise IdentifyError(f"{path}: airborne for {t1 - t0 + 2 * TRIM_S:.1f} s: at least 6 s of flight needed")
    s_in = (f.sp_t >= t0 - 1.0) & (f.sp_t <= t1)
    a_in = (f.att_t >= t0) & (f.att_t <= t1)
    if s_in.sum() < 20 or a_in.sum() < 20:
        raise IdentifyError(f"{path}: too few setpoints ({s_in.sum()}) or attitude samples ({a_in.sum()}) in the air")
    roll = fit_roll(f.sp_t[s_in], f.sp_roll[s_in], f.att_t[a_in], f.roll[a_in])
    p_in = (f.pos_t >= t0) & (f.pos_t <= t1)
    # hovering still: the setpoints whose newest velocity and roll are small
    k = np.clip(np.searchsorted(f.pos_t, f.sp_t, side="right") - 1, 0, len(f.pos_t) - 1)
    v = f.vel[k]
    still = (s_in & (f.sp_t >= t0) & (np.hypot(v[:, 0], v[:, 1]) < STILL_SPEED_M_S[0])
             & (np.abs(v[:, 2]) < STILL_SPEED_M_S[1]) & (np.abs(f.sp_roll) < STILL_ROLL_RAD))  # fmt: skip
    if still.sum() < 10:
        raise IdentifyError(f"{path}: the vehicle never hovers still (speeds below {STILL_SPEED_M_S} m/s)")
    hover, hover_from = float(np.median(f.sp_thrust[still])), ""
    if climb_rate_thrust(f):
        own = f.params.get("MOT_THST_HOVER")
        hover = float(own) if own is not None and 0.0 < own < 1.0 else math.nan
        hover_from = ("ArduCopter's MOT_THST_HOVER: with GUID_OPTIONS 0 the thrust sent is a climb rate"
                      if math.isfinite(hover) else "not identified: GUID_OPTIONS 0 sends a climb rate, "
                      "and the tlog has no MOT_THST_HOVER")  # fmt: skip
    ned, vel = f.ned[p_in], f.vel[p_in]
    noise_pos = float(np.sqrt(np.mean([_white_std(ned[:, i]) ** 2 for i in (0, 1)])))
    noise_vel = float(np.sqrt(np.mean([_white_std(vel[:, i]) ** 2 for i in (0, 1)])))
    period = float(np.median(np.diff(np.sort(f.sp_t[s_in]))))
    match = match_sitl(roll, roll.sp_t, roll.sp) if sitl else None
    return Identification(str(path), roll, hover, int(still.sum()), noise_pos, noise_vel, period,
                          fly1 - fly0, match, hover_from, climb_rate_thrust(f))  # fmt: skip


def plot_fit(ident: Identification, path: str | Path) -> Path:
    """The measured roll against the fitted model's (and the setpoint), with the fit's numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = ident.roll
    deg = 180.0 / math.pi
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(8.0, 5.2), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    t = r.t - r.t[0]
    ax.step(t, r.setpoint * deg, where="post", c="0.6", lw=0.8, label="roll setpoint (SET_ATTITUDE_TARGET)")
    ax.plot(t, r.measured * deg, c="C0", lw=1.2, label="measured roll (ATTITUDE)")
    ax.plot(t, r.model * deg, c="C3", lw=1.0, ls="--",
            label=f"first order + dead time: theta {r.delay_s * 1e3:.0f} ms, tau {r.tau_s * 1e3:.0f} ms")  # fmt: skip
    ax.set_ylabel("roll [deg]")
    ax.set_title(f"Roll response identified from {Path(ident.source).name} (R^2 {r.r2:.2f})")
    ax.grid(alpha=0.3)
    axr.plot(t, (r.measured - r.model) * deg, c="0.3", lw=0.8)
    out_of_fit = ~r.fitted
    if out_of_fit.any():
        ax.plot(t[out_of_fit], r.measured[out_of_fit] * deg, "x", c="C1", ms=4,
                label=f"left out of the fit ({int(out_of_fit.sum())}, beyond {OUTLIER_MAD:g} MAD)")  # fmt: skip
        axr.plot(t[out_of_fit], (r.measured - r.model)[out_of_fit] * deg, "x", c="C1", ms=4)
    ax.legend(fontsize=8)
    axr.set_ylabel("residual [deg]")
    axr.set_xlabel("time in the air [s]")
    axr.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# ---- the built-in SITL's roll response, for the plant the verification flies -----------------------------------


@dataclass(frozen=True)
class SitlMatch:
    """The built-in SITL's inner loop that replays the flight's roll best: its attitude gain [1/s], the link's
    round trip on top of it [s], the replay's residual (R^2), and the SITL's own first order + dead time for that
    gain on the flight's setpoints."""

    att_p: float
    round_trip_s: float
    r2: float
    fopdt: RollFit = field(repr=False)

    @property
    def latency_s(self) -> float:
        return 0.5 * self.round_trip_s


def sitl_replay(att_p: float, sp_t: np.ndarray, sp: np.ndarray, dt: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """The roll [rad] of the built-in SITL's inner loop (PX4's on its SIH quad, the attitude lag 0) with the
    attitude gain ``att_p`` under the setpoints ``sp`` held from each ``sp_t`` (no link delay), on a ``dt``
    grid from ``sp_t[0]``: (t, roll)."""
    import dataclasses

    from sitl.autopilot.px4 import PX4_SIH_INNER_LOOP
    from sitl.config import make_plant
    from sitl.geometry import euler_from_quat, quat_from_euler
    from sitl.inner_loop import InnerLoop, InnerSetpoint
    from sitl.plants.base import RigidState

    plant = make_plant("quad", quad="px4")
    plant.state = RigidState(pos_ned_m=(0.0, 0.0, -50.0), on_ground=False)
    p = PX4_SIH_INNER_LOOP
    inner = InnerLoop(dataclasses.replace(p, att_p=(att_p, att_p, p.att_p[2])))
    hover = plant.hover_collective()
    first = float(sp[0])
    start = InnerSetpoint(quat_from_euler(first, 0.0, 0.0), hover / math.cos(first))
    for _ in range(round(1.0 / dt)):
        plant.step(dt, inner.update(dt, plant.state, start, True), (0.0, 0.0, 0.0))
    grid = np.arange(sp_t[0], sp_t[-1], dt)
    held = sp[np.clip(np.searchsorted(sp_t, grid, side="right") - 1, 0, len(sp) - 1)]
    out = np.empty(len(grid))
    last, cmd = math.nan, start
    for i, r in enumerate(held):
        out[i] = euler_from_quat(plant.state.q)[0]
        if r != last:
            last, cmd = float(r), InnerSetpoint(quat_from_euler(float(r), 0.0, 0.0), hover / math.cos(float(r)))
        plant.step(dt, inner.update(dt, plant.state, cmd, True), (0.0, 0.0, 0.0))
    return grid, out


def match_sitl(fit: RollFit, sp_t: np.ndarray, sp: np.ndarray, lo: float = 2.0, hi: float = 20.0,
               iterations: int = 9) -> SitlMatch:  # fmt: skip
    """The SITL's attitude gain in ``[lo, hi]`` and the delay in front of it that replay the roll of ``fit``
    best (golden section on the gain's log, each gain's best delay by shifting its replay)."""
    t, y = fit.t[fit.fitted], fit.measured[fit.fitted]
    cache: dict[float, tuple[float, float]] = {}

    def err(log_k: float) -> float:
        grid, roll = sitl_replay(math.exp(log_k), sp_t, sp)
        ok = t - DELAYS_S[-1] >= grid[0]
        mm = np.interp((t[ok][None, :] - DELAYS_S[:, None]).ravel(), grid, roll).reshape(len(DELAYS_S), -1)
        r = y[ok][None, :] - mm
        r -= r.mean(axis=1, keepdims=True)
        e = np.sum(r * r, axis=1) / np.sum((y[ok] - y[ok].mean()) ** 2)
        j = int(np.argmin(e))
        cache[log_k] = (float(DELAYS_S[j]), float(e[j]))
        return float(e[j])

    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = math.log(lo), math.log(hi)
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = err(c), err(d)
    for _ in range(iterations):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = err(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = err(d)
    best = min(cache, key=lambda k: cache[k][1])
    k = math.exp(best)
    grid, roll = sitl_replay(k, sp_t, sp)
    own = fit_roll(sp_t, sp, t, np.interp(t, grid, roll))
    return SitlMatch(k, cache[best][0], 1.0 - cache[best][1], own)


def from_flight(ident: Identification, *, period_s: float | None = None, estimator: str = "backward",
                eps_m: float = 0.0) -> Conditions:  # fmt: skip
    """The tuning's conditions for the identified plant: the flight's period (unless ``period_s``), its position
    noise, its one-way latency (the SITL match's, else half the fitted delay) within +-25 % (at least +-5 ms),
    and the built-in SITL's inner loop and hover thrust for the verification flights (the SITL's own hover when
    the flight's is not known)."""
    from pvtol_mav.batch.tuning.objective import Conditions

    m = ident.sitl
    lat = m.latency_s if m is not None else 0.5 * ident.roll.delay_s
    half = max(0.005, 0.25 * lat)
    return Conditions(
        period_s=round(period_s if period_s is not None else ident.period_s, 4), estimator=estimator,
        noise_m=min(0.5, ident.noise_pos_m), latency_s=(max(0.0, lat - half), min(1.0, lat + half)), eps_m=eps_m,
        inner_att_p=None if m is None else round(m.att_p, 3),
        hover_thrust=round(min(0.8, max(0.1, ident.hover_thrust)), 3) if ident.hover_known else None,
    )  # fmt: skip
