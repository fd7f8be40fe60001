"""What the control loop sends to the autopilot: SET_ATTITUDE_TARGET stamped with the time of the state frame it
answers. On the vehicle's clock (a lockstep simulator, docs/lockstep.md) each frame gets one answer, sent after the
sequence has reacted to it (``lockstep.AnswerAfterReactions``): a setpoint, a failsafe's last word, or, once the
stream has stopped, SYSTEM_TIME stamped with the frame's time. Nothing flies on SYSTEM_TIME, so the autopilot's
own offboard-loss failsafe still acts, in simulated time, as it would on a vehicle."""

from __future__ import annotations

from collections.abc import Callable

from pvtol_mav.link.collector import Collector
from pvtol_mav.link.connection import LinkBase
from pvtol_mav.link.dialects.base import IGNORE_BODY_RATES
from pvtol_mav.link.messages import LOCAL_POSITION_NED, Message
from pvtol_mav.offboard.lockstep import AnswerAfterReactions
from pvtol_mav.offboard.setpoint import Setpoint


class SetpointOut:
    def __init__(self, link: LinkBase, now_s: Callable[[], float], tick: Callable[[], None], lockstep: bool) -> None:
        """``now_s``: the newest position sample's time [vehicle s]; ``tick``: the control tick a sample runs."""
        self.link = link
        self._now_s = now_s
        self._tick = tick
        self._answers = AnswerAfterReactions(tick) if lockstep else None
        self.answered_ms = -1  # the stamp of the last setpoint (or SYSTEM_TIME) sent: the frames it answered
        self.last_collective = 0.0
        self._last_word: Setpoint | None = None
        self.collector = Collector()  # the garbage collector's pauses after the setpoints, not before (collector.py)

    @property
    def lockstep(self) -> bool:
        return self._answers is not None

    def sample(self) -> None:
        """A state sample came: answer it now, or on the vehicle's clock once what it set going has run."""
        if self._answers is not None:
            self._answers.request()
        else:
            self._tick()

    def unused_frame(self, msg: Message) -> None:
        """A state frame the vehicle view did not use: on the vehicle's clock it is answered all the same, unless
        an answer already sent is newer (one out of order, or ``t = 0`` offered again after a lost ATTITUDE)."""
        frame = LOCAL_POSITION_NED.of(msg)
        if self._answers is not None and frame is not None and frame.time_boot_ms > self.answered_ms:
            self._answers.request()

    def send(self, sp: Setpoint) -> None:
        # stamped with the time of the newest position sample (0 before one): the frame it answers, as a lockstep
        # simulator reads it (an attitude sample's time, often later, would answer frames still to come)
        ms = self.answered_ms = round(self._now_s() * 1000) & 0xFFFFFFFF
        self.last_collective = sp.collective
        link = self.link
        link.send(link.mav.set_attitude_target_encode(
            ms, link.target_system, link.target_component, IGNORE_BODY_RATES, list(sp.q), sp.roll_rate_rad_s, 0.0,
            0.0, sp.thrust,
        ))  # fmt: skip
        self.collector.after_send()

    def last_word(self, sp: Setpoint) -> None:
        """The stream's last setpoint (a failsafe's neutral one): now, or on the vehicle's clock as the answer to
        the frame, after what the failsafe sent (a LAND command), so that a lockstep simulator reads them together."""
        if self._answers is None:
            self.send(sp)
        else:
            self._last_word = sp
            self._answers.request()

    def stopped(self) -> None:
        """A frame after the stream has stopped: on the vehicle's clock, the last word, else SYSTEM_TIME."""
        self.collector.release()
        if self._answers is None or self.answered_ms < 0:
            return
        if self._last_word is not None:
            sp, self._last_word = self._last_word, None
            self.send(sp)
            return
        link = self.link
        self.answered_ms = round(self._now_s() * 1000) & 0xFFFFFFFF
        link.send(link.mav.system_time_encode(0, self.answered_ms))
