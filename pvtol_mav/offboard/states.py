"""The flight's vocabulary: what it streams and which phase it is in. String enums, so that what goes to the
report, the log and MQTT is the plain word (``Phase.HOVER == "hover"``)."""

from __future__ import annotations

from enum import StrEnum


class Streaming(StrEnum):
    """What the control loop sends on each state sample."""

    OFF = "off"  # nothing: before the set-up, after a failsafe, at the end (the autopilot's failsafe acts)
    IDLE = "idle"  # level, minimum thrust
    SPOOL = "spool"  # armed on the ground, the collective ramping until lift-off (liftoff.py)
    LAW = "law"  # the chapter's laws
    SETTLE = "settle"  # after a touchdown the estimate saw: the collective down to the minimum, watching for a fall

    @property
    def armed_flight(self) -> bool:
        """Spooling up or under the laws: what a stop lands, and what the watchdog and a mode change stop."""
        return self in (Streaming.SPOOL, Streaming.LAW)


class Phase(StrEnum):
    """The flight's phases, in the order a mission goes through them (and the three ways it can end early)."""

    CONNECT = "connect"
    CONNECTED = "connected"
    ESTIMATE = "estimate"
    STREAMING = "streaming"
    WAITING_TAKEOFF = "waiting for take-off"
    OFFBOARD = "offboard"
    ARMED = "armed"
    LIFTOFF = "liftoff"
    TAKEOFF = "takeoff"
    HOVER = "hover"
    TRAJECTORY = "trajectory"
    TARGET = "target"
    LAND = "land"
    TOUCHDOWN = "touchdown"
    DISARMED = "disarmed"
    FAILSAFE = "failsafe"
    ABORTED = "aborted"
    STOPPED = "stopped"


# the mission's phases (mission.py) and those of a landing or a new target planned in flight
UNDER_LAWS = frozenset({Phase.TAKEOFF, Phase.HOVER, Phase.TRAJECTORY, Phase.TARGET, Phase.LAND, Phase.TOUCHDOWN})
FLOWN = frozenset({Phase.HOVER, Phase.TRAJECTORY, Phase.TARGET})  # the trims integrate, ground contact is watched
LEARN_HOVER = FLOWN | {Phase.TAKEOFF}  # the hover thrust is learnt
INTERRUPTED = frozenset({Phase.FAILSAFE, Phase.ABORTED})  # the sequence's waits end
ENDED = frozenset({Phase.STOPPED, Phase.FAILSAFE, Phase.ABORTED, Phase.DISARMED})  # nothing more to command
LANDING = frozenset({Phase.LAND, Phase.TOUCHDOWN})
