"""Sensor models: what the autopilot's estimator would report, with noise and bias, by preset."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from sitl.geometry import Quat, Vec3, quat_from_euler, quat_mul
from sitl.plants.base import RigidState


@dataclass(frozen=True)
class SensorModel:
    """Standard deviations and biases of the state estimate [SI]; ``latency_s`` delays it. ``wander_std_m``: a
    position error that wanders slowly (first-order Gauss-Markov, correlation time ``wander_tau_s``, one for all
    axes or north, east, down), as a GPS-aided estimate does; ``wander_smooth_s`` > 0 (one for all axes or per
    axis) passes it through a low-pass of that time constant, so that it is smooth as an estimator's error is (not
    rough as a random walk), and the velocity estimate then carries its rate, as EKF2's does. ``att_bias_rad``: the
    attitude estimate's error (roll, pitch, yaw), which the autopilot's own inner loop flies on too: a vehicle
    whose estimate reads level is tilted by minus this, and needs a trim of this much to hover still.
    ``gyro_noise_rad_s`` (roll, pitch, yaw): white gyro noise, a new draw every ``gyro_sample_s``, which the
    autopilot's inner loop sees on its rates and its attitude estimate integrates (strapdown), corrected towards the
    truth with time constant ``att_correction_tau_s``: the attitude error random-walks and the rate loop, seeing the
    same noise, flies the estimate (``Sensors.step`` advances it each physics step). ``vel_wander_std_m_s``: a
    velocity error of its own (first-order Gauss-Markov, correlation time ``vel_wander_tau_s``, one for all axes or
    north, east, down), not the rate of the position's error: the velocity estimate then disagrees with the rate of
    the position estimate, as stock EKF2's horizontal velocity on SIH does. ``range_aid_above_m`` > 0: above this
    true height the autopilot's range aid is on, and the height estimate sinks against the truth at
    ``range_aid_sink_m_s`` (the vertical velocity estimate carrying it), an error that stays when the aid goes off
    below it: stock EKF2's range-height bias on SIH."""

    pos_std_m: float = 0.001
    vel_std_m_s: float = 0.005
    att_std_rad: float = math.radians(0.1)
    rate_std_rad_s: float = 0.005
    pos_bias_m: Vec3 = (0.0, 0.0, 0.0)
    latency_s: float = 0.0
    wander_std_m: Vec3 = (0.0, 0.0, 0.0)
    wander_tau_s: float | Vec3 = 20.0
    wander_smooth_s: float | Vec3 = 0.0
    att_bias_rad: Vec3 = (0.0, 0.0, 0.0)
    # the part of the upward speed a holding ground hides (sitl.plants.quad ground_release_m_s) that the estimate
    # shows, climbing by it, while the vehicle is held; the climb fades within ~0.2 s once it is let go
    held_seen: float = 0.0
    gyro_noise_rad_s: Vec3 = (0.0, 0.0, 0.0)
    gyro_sample_s: float = 0.004
    att_correction_tau_s: float = 2.0
    vel_wander_std_m_s: Vec3 = (0.0, 0.0, 0.0)
    vel_wander_tau_s: float | Vec3 = 2.5
    range_aid_above_m: float = 0.0
    range_aid_sink_m_s: float = 0.0

    def __post_init__(self) -> None:
        if not all(t > 0 for t in self.wander_taus):
            raise ValueError(f"SensorModel.wander_tau_s must be > 0, got {self.wander_tau_s!r}")
        if not all(t >= 0 for t in _per_axis(self.wander_smooth_s)):
            raise ValueError(f"SensorModel.wander_smooth_s must be >= 0, got {self.wander_smooth_s!r}")
        if any(not v >= 0 for v in self.wander_std_m):
            raise ValueError(f"SensorModel.wander_std_m must be >= 0, got {self.wander_std_m!r}")
        if any(not v >= 0 for v in self.gyro_noise_rad_s) or not self.gyro_sample_s > 0:
            raise ValueError(f"SensorModel.gyro_noise_rad_s must be >= 0 and gyro_sample_s > 0, got "
                             f"{self.gyro_noise_rad_s!r}, {self.gyro_sample_s!r}")  # fmt: skip
        if any(not v >= 0 for v in self.vel_wander_std_m_s) or not all(t > 0 for t in _per_axis(self.vel_wander_tau_s)):
            raise ValueError(f"SensorModel.vel_wander_std_m_s must be >= 0 and vel_wander_tau_s > 0, got "
                             f"{self.vel_wander_std_m_s!r}, {self.vel_wander_tau_s!r}")  # fmt: skip
        if not self.range_aid_above_m >= 0 or not math.isfinite(self.range_aid_sink_m_s):
            raise ValueError(f"SensorModel.range_aid_above_m must be >= 0 and range_aid_sink_m_s finite, got "
                             f"{self.range_aid_above_m!r}, {self.range_aid_sink_m_s!r}")  # fmt: skip
        if not self.att_correction_tau_s > 0:
            raise ValueError(f"SensorModel.att_correction_tau_s must be > 0, got {self.att_correction_tau_s!r}")

    @property
    def att_wander_std_rad(self) -> Vec3:
        """The stationary std of the attitude error the gyro noise makes: n sqrt(T tau / 2) per axis."""
        k = math.sqrt(self.gyro_sample_s * self.att_correction_tau_s / 2.0)
        n = self.gyro_noise_rad_s
        return (n[0] * k, n[1] * k, n[2] * k)

    @property
    def wander_taus(self) -> Vec3:
        return _per_axis(self.wander_tau_s)


def _per_axis(v: float | Vec3) -> Vec3:
    return (v, v, v) if isinstance(v, int | float) else v


PRESETS: dict[str, SensorModel] = {
    "none": SensorModel(0.0, 0.0, 0.0, 0.0),
    # a motion-capture system feeding the autopilot's estimator
    "mocap": SensorModel(),
    # the chapter's quad experiment: a Polhemus magnetic tracker over RS232
    "polhemus": SensorModel(pos_std_m=0.005, vel_std_m_s=0.03, att_std_rad=math.radians(0.3), latency_s=0.01),
    # the chapter's PVTOL: a camera at 1 cm = 2.5-5 px, 40 ms per frame
    "vision": SensorModel(pos_std_m=0.004, vel_std_m_s=0.05, att_std_rad=math.radians(0.5), latency_s=0.04),
    # a GPS-aided estimate as PX4's SIH gives it with range aid off (EKF2_RNG_CTRL = 0, a changed set-up:
    # benchmarks.real_sitl.PX4_SIH_RANGE_AID_OFF; stock PX4 is "px4-stock" below) (notes/real-sitl.md: GPS eph
    # ~0.9 m, the estimate 0.1-0.4 m from the truth and wandering slowly). Its error in two real SIH flights (the ulogs'
    # vehicle_local_position against vehicle_local_position_groundtruth, airborne, docs/fidelity.md): smooth, no white
    # noise above ~1 mm in position and ~5 mm/s in velocity from one 8 ms sample to the next; the height 0.17-0.22 m
    # (std) with an autocorrelation of 0.78-0.88 at 1 s, 0.6-0.7 at 2 s, 0.4 at 3 s; its rate 0.11-0.15 m/s, in the
    # velocity estimate too; horizontally 0.05-0.31 m, 0.05-0.14 m/s, correlated longer. Its attitude (vehicle_attitude
    # against vehicle_attitude_groundtruth, airborne: docs/fidelity.md) random-walks off the truth by 0.51 deg/s^0.5 in
    # roll and 0.25 in pitch (the std of its change over 0.1 s 0.16 / 0.08 deg, over 1 s 0.55 / 0.28 deg): SIH's white
    # gyro noise, 0.14 / 0.07 / 0.03 rad/s on each 4 ms sample (simulator_sih/sih.cpp reconstruct_sensors_signals),
    # integrated by EKF2 (0.14 rad/s * 0.004 s^0.5 = 0.51 deg/s^0.5), corrected over ~2 s: in the 5 s of hover before
    # the roll step (30 boots) the roll error's std 0.29 deg (median), its change over the 5 s 0.35 deg, its mean 0.40
    # deg off zero; tau = 2 s gives 0.29, 0.37, 0.41 deg (3.8 s: 0.32, 0.48, 0.59)
    "gps": SensorModel(
        pos_std_m=0.001,
        vel_std_m_s=0.005,
        att_std_rad=math.radians(0.01),  # the ulogs' vehicle_attitude: 0.01 deg from one 4 ms sample to the next
        wander_std_m=(0.25, 0.25, 0.22),
        wander_tau_s=(20.0, 20.0, 3.0),
        wander_smooth_s=(0.5, 0.5, 1.5),
        gyro_noise_rad_s=(0.14, 0.07, 0.03),
        gyro_sample_s=0.004,
        att_correction_tau_s=2.0,
    ),
    # ArduCopter's EKF3 on its SITL (default SIM_* sensors, no GPS noise), its estimate (dataflash XKF1, ATT)
    # against the simulator's truth (SIM2, SIM) in a 1 m hover under its own position hold (docs/fidelity.md):
    # position error 0.5 cm std horizontally, 0.3 cm vertically, wandering (autocorrelation 0.8 over 1 s: ~4.5 s),
    # under 0.04 cm from one 10 Hz sample to the next; velocity error 0.2 cm/s; attitude 0.03 deg std about a bias
    # of +0.11 deg roll, +0.10 deg pitch: the service's hover there holds a roll trim of +0.1-0.2 deg. While the
    # SITL's ground holds the vehicle (its upward speed building to 1.2 m/s over ~1.1 s, hidden) EKF3's estimate
    # climbs at 0.17 of that speed (-0.2 m/s at -1.13 m/s), 10 cm by the leap, back on the truth 0.2 s after it.
    "ekf3": SensorModel(
        pos_std_m=0.0003,
        vel_std_m_s=0.002,
        att_std_rad=math.radians(0.03),
        rate_std_rad_s=0.002,
        wander_std_m=(0.005, 0.005, 0.003),
        wander_tau_s=4.5,
        att_bias_rad=(math.radians(0.11), math.radians(0.10), 0.0),
        held_seen=0.17,
    ),
}

# PX4 SIH's EKF2 with its stock parameters (conditional range aid, EKF2_RNG_CTRL = 1): six cold boots flown by
# the service, three default missions and three of the chapter's 20 cm hover (benchmarks/px4_estimate.py;
# docs/fidelity.md "PX4 SIH's estimate with stock parameters"), airborne, pooled. The range aid comes on from
# 0.28-0.29 m true height (off on the ground and in the chapter's hover); while it is on, the height estimate
# sinks against the truth at 0.024-0.10 m/s (median 0.06) in every flight, the error EKF2's range-height bias
# (estimator_rng_hgt_bias), SIH's rangefinder itself exact: by the end of each flight the vehicle was 0.7-3 m
# above what its estimate said. About that trend the error wanders 0.12-0.44 m (std), correlated ~0.9 at 1 s,
# 0.7 at 2 s, 0.5 at 3 s, smooth, its rate in the vertical velocity (correlation 0.86-0.99). Horizontally the
# position error smooth (its rate 0.05-0.1 m/s over 0.5 s), 0.07 m (north) and 0.19 m (east) std about offsets
# of up to 0.38 m; the velocity error its own: 0.11 m/s north, 0.32 m/s east (the service's lateral axis, in
# hover too), correlated 0.82-0.87 at 1 s and 0.57-0.67 at 2 s, only 0.1-0.41 with the position error's rate
# (SIH's truth: its velocity is its position's rate to 1 mm/s): the disagreement the service's estimator
# "auto" detects. Its attitude and white noise are "gps"'s.
PRESETS["px4-stock"] = replace(
    PRESETS["gps"],
    wander_std_m=(0.2, 0.25, 0.35),
    wander_tau_s=(10.0, 10.0, 6.0),
    wander_smooth_s=(1.5, 1.5, 2.0),
    vel_wander_std_m_s=(0.11, 0.3, 0.0),
    vel_wander_tau_s=5.0,
    range_aid_above_m=0.28,
    range_aid_sink_m_s=0.06,
)


class Sensors:
    """``att_seed`` seeds the gyro noise's own draws (``SensorModel.gyro_noise_rad_s``), apart from ``rng``'s."""

    def __init__(self, model: SensorModel, rng: random.Random, att_seed: int | str = 0) -> None:
        self.model = model
        self.rng = rng
        self.att_wander: list[float] | None = None  # the wandering attitude error now [rad]; None: not yet drawn
        self.gyro_noise: Vec3 = (0.0, 0.0, 0.0)  # the gyro noise of the sample now [rad/s]
        self._gyro_clock = 0.0  # [s] until the next gyro sample
        self._att_rng = random.Random(att_seed)
        self.att_wanders = any(v > 0 for v in model.gyro_noise_rad_s)
        self.wander: list[float] = [0.0, 0.0, 0.0]  # the wandering position error now [m, NED]
        self._drive: list[float] = [0.0, 0.0, 0.0]  # the Gauss-Markov process the smoothed wander follows
        self.wander_rate: list[float] = [0.0, 0.0, 0.0]  # [m/s] (smoothed wander)
        self._wander_t: float | None = None
        self.vel_wander: list[float] = [0.0, 0.0, 0.0]  # the velocity's own wandering error now [m/s, NED]
        self._vel_wanders = any(v > 0 for v in model.vel_wander_std_m_s)
        self.range_sink: list[float] = [0.0, 0.0]  # the range aid's height error now [m, down], its rate [m/s]
        self._range_sinks = model.range_aid_above_m > 0 and model.range_aid_sink_m_s != 0
        self._wanders = any(v > 0 for v in model.wander_std_m) or self._vel_wanders or self._range_sinks
        self._att_bias: Quat | None = quat_from_euler(*model.att_bias_rad) if any(model.att_bias_rad) else None
        self.held_climb: tuple[float, float] = (0.0, 0.0)  # what the estimate shows of a held vehicle: up [m], [m/s]

    def ground_held(self, dt_s: float, held_up_m_s: float) -> None:
        """One physics step of a vehicle the ground holds at ``held_up_m_s`` of hidden upward speed (0: not held):
        the estimate climbs at ``held_seen`` of it, and its climb fades (0.2 s) once the vehicle is let go."""
        up, v = self.held_climb
        if held_up_m_s > 0.0:
            v = self.model.held_seen * held_up_m_s
            up += v * dt_s
        elif up != 0.0:
            k = min(1.0, dt_s / 0.2)
            up, v = (0.0, 0.0) if up < 1e-3 else (up * (1.0 - k), v * (1.0 - k))
        self.held_climb = (up, v)

    def step(self, dt_s: float) -> None:
        """One physics step of the gyro noise and the attitude error it integrates (``gyro_noise_rad_s``); the first
        call draws the error from its stationary distribution."""
        m, g = self.model, self._att_rng.gauss
        w = self.att_wander
        if w is None:
            w = self.att_wander = [g(0.0, sd) for sd in m.att_wander_std_rad]
        self._gyro_clock -= dt_s
        if self._gyro_clock <= 1e-9:
            self._gyro_clock += m.gyro_sample_s
            n = m.gyro_noise_rad_s
            self.gyro_noise = (g(0.0, n[0]), g(0.0, n[1]), g(0.0, n[2]))
        keep = 1.0 - dt_s / m.att_correction_tau_s
        for i in range(3):
            w[i] = w[i] * keep + self.gyro_noise[i] * dt_s
        bias = m.att_bias_rad
        self._att_bias = quat_from_euler(bias[0] + w[0], bias[1] + w[1], bias[2] + w[2])

    def attitude_estimate(self, s: RigidState) -> RigidState:
        """``s`` as the autopilot's own controllers see it: its attitude with the estimate's bias (``att_bias_rad``)
        and the error its gyro noise integrates, its rates with that noise (``gyro_noise_rad_s``), and the climb a
        held vehicle's estimate shows (``held_seen``). ``s`` itself when the model has none of them."""
        return self._estimate(s, gyro_noise=True)

    def _estimate(self, s: RigidState, gyro_noise: bool) -> RigidState:
        if self._att_bias is None and self.held_climb == (0.0, 0.0):
            return s
        q = s.q if self._att_bias is None else quat_mul(s.q, self._att_bias)
        up, v = self.held_climb
        p, w, r = s.pos_ned_m, s.vel_ned_m_s, s.rates_frd_rad_s
        if gyro_noise and self.att_wanders:
            n = self.gyro_noise
            r = (r[0] + n[0], r[1] + n[1], r[2] + n[2])
        return RigidState((p[0], p[1], p[2] - up), (w[0], w[1], w[2] - v), q, r, s.on_ground, s.accel_ned_m_s2)

    def snapshot(self) -> tuple[object, ...]:
        """What the next draws depend on, for ``restore``."""
        att = None if self.att_wander is None else list(self.att_wander)
        return (self.rng.getstate(), list(self.wander), list(self._drive), list(self.wander_rate), self._wander_t,
                self._att_rng.getstate(), att, self._att_bias, self.gyro_noise, self._gyro_clock,
                list(self.vel_wander), list(self.range_sink))  # fmt: skip

    def restore(self, state: tuple[object, ...]) -> None:
        rng, wander, drive, rate, wander_t, att_rng, att, att_bias, gyro_noise, gyro_clock, vel_wander, sink = state
        self.rng.setstate(rng)  # type: ignore[arg-type]
        self._att_rng.setstate(att_rng)  # type: ignore[arg-type]
        self.att_wander = None if att is None else list(att)  # type: ignore[call-overload]
        self._att_bias = att_bias  # type: ignore[assignment]
        self.gyro_noise = gyro_noise  # type: ignore[assignment]
        self._gyro_clock = gyro_clock  # type: ignore[assignment]
        self.wander[:] = wander  # type: ignore[call-overload]
        self._drive[:] = drive  # type: ignore[call-overload]
        self.wander_rate[:] = rate  # type: ignore[call-overload]
        self.vel_wander[:] = vel_wander  # type: ignore[call-overload]
        self.range_sink[:] = sink  # type: ignore[call-overload]
        self._wander_t = wander_t  # type: ignore[assignment]

    def _wander(self, t_s: float | None, height_m: float = 0.0) -> tuple[float, float, float]:
        """The wandering error at ``t_s`` [s] (advanced from the last call; None: not advanced), the vehicle
        ``height_m`` up (the range aid's)."""
        m, w, gm = self.model, self.wander, self._drive  # gm: the Gauss-Markov process (w itself if not smoothed)
        smooth = _per_axis(m.wander_smooth_s)
        if t_s is not None:
            taus = m.wander_taus
            if self._wander_t is None:  # starts from its stationary distribution
                gm[:] = [self.rng.gauss(0.0, sd) for sd in m.wander_std_m]
                w[:] = gm
                if self._vel_wanders:
                    self.vel_wander[:] = [self.rng.gauss(0.0, sd) for sd in m.vel_wander_std_m_s]
            elif t_s > self._wander_t:
                dt = t_s - self._wander_t
                for i in range(3):
                    a = math.exp(-dt / taus[i])
                    gm[i] = a * gm[i] + math.sqrt(1.0 - a * a) * self.rng.gauss(0.0, m.wander_std_m[i])
                    step = (gm[i] - w[i]) * (1.0 - math.exp(-dt / smooth[i]) if smooth[i] > 0 else 1.0)
                    w[i] += step
                    self.wander_rate[i] = step / dt if smooth[i] > 0 else 0.0
                if self._range_sinks:
                    on = height_m > m.range_aid_above_m
                    self.range_sink[1] = m.range_aid_sink_m_s if on else 0.0
                    self.range_sink[0] += self.range_sink[1] * dt
                if self._vel_wanders:
                    vtaus, vw = _per_axis(m.vel_wander_tau_s), self.vel_wander
                    for i in range(3):
                        a = math.exp(-dt / vtaus[i])
                        vw[i] = a * vw[i] + math.sqrt(1.0 - a * a) * self.rng.gauss(0.0, m.vel_wander_std_m_s[i])
            self._wander_t = t_s
        return (w[0], w[1], w[2])

    def measure(self, s: RigidState, t_s: float | None = None) -> RigidState:
        """The estimate of ``s``; ``t_s`` [s] advances the wandering error (the preset's ``wander_std_m``)."""
        m = self.model
        g = self.rng.gauss
        noiseless = m.pos_std_m == m.vel_std_m_s == m.att_std_rad == m.rate_std_rad_s == 0.0
        # what the estimate gets wrong without white noise, as the autopilot flies on it (the rates without the raw
        # gyro noise: PX4 reports its filtered rates)
        s = self._estimate(s, gyro_noise=False)
        if noiseless and m.pos_bias_m == (0, 0, 0) and not self._wanders:
            return s
        bias = m.pos_bias_m
        vel_bias = (0.0, 0.0, 0.0)
        if self._wanders:
            wn, we, wd = self._wander(t_s, -s.pos_ned_m[2])
            sink, sink_rate = self.range_sink
            bias = (bias[0] + wn, bias[1] + we, bias[2] + wd + sink)
            r, vw = self.wander_rate, self.vel_wander
            vel_bias = (r[0] + vw[0], r[1] + vw[1], r[2] + vw[2] + sink_rate)
        pos = tuple(p + b + g(0.0, m.pos_std_m) for p, b in zip(s.pos_ned_m, bias, strict=True))
        vel = tuple(v + b + g(0.0, m.vel_std_m_s) for v, b in zip(s.vel_ned_m_s, vel_bias, strict=True))
        dq: Quat = quat_from_euler(g(0.0, m.att_std_rad), g(0.0, m.att_std_rad), g(0.0, m.att_std_rad))
        rates = tuple(r + g(0.0, m.rate_std_rad_s) for r in s.rates_frd_rad_s)
        return RigidState(
            (pos[0], pos[1], pos[2]),
            (vel[0], vel[1], vel[2]),
            quat_mul(s.q, dq),
            (rates[0], rates[1], rates[2]),
            s.on_ground,
            s.accel_ned_m_s2,
        )
