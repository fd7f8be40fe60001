"""Slow integral (trim) action around the chapter's law, which has none.

The law drives ``phi`` to ``phi_r`` and ``x`` to ``x_r`` only if the roll the vehicle reports is the roll that
holds it still. A roll trim, an attitude-estimate bias or a steady wind breaks that: the law then settles where
its innermost saturation balances, a steady lateral offset of ``6 phi_bias L0`` (the linearised law,
``u2 = -(6 phi + 4 phi' - 4 x' - x)``). The roll trim ``b`` estimates that bias and hands the law
``phi + b``: with the lateral error ``e = lat - lat_ref`` [m], ``b' = e / (6 L0 tau)``, so a constant bias is taken
out with the time constant ``tau`` [s] (the linearised closed loop of ``b`` is first order).

The altitude's counterpart is the hover-thrust scale (thrust-meaning autopilots: ``u1`` is multiplied by it) or,
where the autopilot reads ``thrust`` as a climb rate, a climb-rate trim, both with the time constant ``tau_z``.

The climb trim integrates only in hover, trajectory or a new target and within ``window_m`` of the reference (no
wind-up on the ground, during a step, the take-off or the landing); the roll trim from the hover on (a
take-off's lateral transient is no bias: docs/guide/flight.md), the hover thrust from the take-off on, not when
landing. All are clamped.

The roll trim works beyond ``window_m`` too, where the vehicle has stopped short of the reference: there a bias
holds it (the nested saturations settle far off when the bias is larger than the innermost level allows: a
vehicle 0.9 m short of a step's end holding 2 deg of roll). Beyond the window the error counts only up to
``window_m`` (the rate at the window's edge) and is weighted by how still the vehicle is, ``1 - |v| / SETTLED_M_S``:
a vehicle on its way (a step's transient) winds nothing up.
"""

from __future__ import annotations

import math

from pvtol_mav.offboard.spec import TrimSpec

THRUST_SCALE_LIMITS = (0.7, 1.3)
CLIMB_TRIM_MAX_M_S = 0.5
SETTLED_M_S = 0.15  # beyond the window, the roll trim integrates while the lateral speed is under this [m/s]


class Trim:
    def __init__(self, spec: TrimSpec, length_m: float, estimate_hover: bool, climb_kp: float = 1.0) -> None:
        """``estimate_hover``: learn the hover thrust (only when ``spec.enabled`` too); ``climb_kp`` [1/s]: the
        climb-rate demand per metre of altitude error, in climb-rate semantics."""
        self.spec = spec
        self.climb_kp = climb_kp
        self.length_m = length_m
        self.estimate_hover = estimate_hover and spec.enabled
        self.roll_rad = 0.0  # b: added to the measured roll before the law
        self.thrust_scale = 1.0  # multiplies u1 (thrust meaning)
        self.climb_m_s = 0.0  # added to the climb demand (climb-rate meaning)

    def rescale(self, length_m: float, climb_kp: float) -> None:
        """Another gain set's ``L0`` [m] and climb gain [1/s] (the gain schedule): what was learnt is kept."""
        self.length_m, self.climb_kp = length_m, climb_kp

    def reset(self) -> None:
        self.roll_rad = 0.0
        self.thrust_scale = 1.0
        self.climb_m_s = 0.0

    def update(
        self,
        lat_err_m: float,
        up_err_m: float,
        dt_s: float,
        flown: bool,
        learn_hover: bool,
        lateral: bool | None = None,
        v_lat_m_s: float = 0.0,
    ) -> None:
        """``lat_err_m = lat - lat_ref``, ``up_err_m = up_ref - up`` [m]; ``dt_s`` [s]. ``flown``: hover,
        trajectory or a new target (the roll and climb trims integrate); ``learn_hover``: airborne and not
        landing (the hover thrust is learnt from the take-off on: a wrong hover thrust is what makes a take-off
        overshoot, and its error is no wind-up risk, being clamped); ``lateral``: the roll trim integrates (default:
        ``flown``); ``v_lat_m_s``: the lateral speed [m/s], which decides beyond the window whether the vehicle has
        stopped short."""
        s = self.spec
        if dt_s <= 0 or not (math.isfinite(lat_err_m) and math.isfinite(up_err_m)):
            return
        if (flown if lateral is None else lateral) and s.enabled:
            lim = math.radians(s.max_roll_deg)
            e = lat_err_m
            if abs(e) > s.window_m:
                still = max(0.0, 1.0 - abs(v_lat_m_s) / SETTLED_M_S) if math.isfinite(v_lat_m_s) else 0.0
                e = math.copysign(s.window_m, e) * still
            b = self.roll_rad + e / (6.0 * self.length_m * s.lateral_time_s) * dt_s
            self.roll_rad = min(lim, max(-lim, b))
        if learn_hover and self.estimate_hover:
            # u1 ~ 1 + a2 e / L0 near hover: a scale error k is an altitude offset (k - 1) L0 / a2; taking it out
            # with time constant tau_z: k' = e / (L0 tau_z) (a2 = 1 order of magnitude)
            lo, hi = THRUST_SCALE_LIMITS
            k = self.thrust_scale + up_err_m / (self.length_m * s.altitude_time_s) * dt_s
            self.thrust_scale = min(hi, max(lo, k))
        if flown and s.enabled and abs(up_err_m) <= s.window_m:
            c = self.climb_m_s + self.climb_kp * up_err_m / s.altitude_time_s * dt_s
            self.climb_m_s = min(CLIMB_TRIM_MAX_M_S, max(-CLIMB_TRIM_MAX_M_S, c))
