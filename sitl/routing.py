"""The SITL's MAVLink endpoints and what flows between them: the downlink's and uplink's queues (through the
link's faults, in simulated time), lockstep's hold on what goes out, routing between the links as the autopilots
do, and where the autopilot's words go."""

from __future__ import annotations

import heapq
import logging
import math
import select
from collections.abc import Callable, Iterator
from typing import Any

from sitl.autopilot.base import Autopilot
from sitl.autopilot.vocabulary import COMPID
from sitl.clock import Lockstep, WallClock
from sitl.faults import LinkShaper
from sitl.link import Endpoint

log = logging.getLogger(__name__)

GCS_TIMEOUT_S = 3.0  # a ground station whose HEARTBEAT stops is gone after this (telemetry_status, 3 s in PX4)


class Router:
    """The endpoints, in the order of the configuration's URLs (the first is SERIAL0 for ArduPilot), and the
    queues between them and the vehicle. ``gcs_only_statustext``: STATUSTEXT only where a ground station is heard
    (PX4 with events)."""

    def __init__(self, sysid: int, lockstep: Lockstep, uplink: LinkShaper, downlink: LinkShaper,
                 wall: WallClock, now: Callable[[], float], count: Callable[[str], None],
                 gcs_only_statustext: bool) -> None:  # fmt: skip
        self.sysid = sysid
        self.lockstep = lockstep
        self.uplink = uplink
        self.downlink = downlink
        self.wall = wall
        self.now = now
        self.count = count
        self.endpoints: list[Endpoint] = []
        self.routes: dict[tuple[int, int], Endpoint] = {}  # (system, component) -> the endpoint it was heard on
        # (release_t, seq, bytes, endpoint, the frame's time_boot_ms or -1 for any other message)
        self.outq: list[tuple[float, int, bytes, int, int]] = []
        self.inq: list[tuple[float, int, Any, int]] = []
        self.seq = 0
        # PX4 with events sends STATUSTEXT only where a ground station is heard (a HEARTBEAT of MAV_TYPE_GCS
        # within GCS_TIMEOUT_S: mavlink_main is_gcs_connected); endpoint index -> when
        self.gcs_heard: dict[int, float] | None = {} if gcs_only_statustext else None

    # ---- the endpoints -------------------------------------------------------------------------------------
    def open(self, urls: tuple[str, ...], signing_key: bytes | None) -> None:
        for url in urls:
            self.endpoints.append(Endpoint(url, self.sysid, COMPID, signing_key))
            log.info("MAVLink endpoint %s", url)

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
        self.endpoints.clear()

    def select(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` [wall s] for input on any endpoint."""
        fds = [fd for fd in (ep.fileno() for ep in self.endpoints) if fd is not None]
        if fds:
            try:
                select.select(fds, [], [], timeout_s)
            except (OSError, ValueError):
                self.wall.sleep(timeout_s)
        else:
            self.wall.sleep(timeout_s)

    # ---- the downlink --------------------------------------------------------------------------------------
    def queue(self, buf: bytes, index: int, kind: str, frame_ms: int = -1) -> None:
        ls, t_s = self.lockstep, self.now()
        # the faults' draws by endpoint and kind; what a lockstep start sends at t = 0 (the replies, offered
        # again and again as often as the wall clock says) from a stream of its own, and without latency: the
        # clock stands
        stream = f"{index}/{kind}" if ls.started else f"{index}/{kind}/t0"
        # the t = 0 telemetry is offered whole: the link's faults act from the start (and the controller knows
        # the offer is complete when its frame comes)
        release = t_s if ls.offering else self.downlink.release_time(t_s, stream)
        if release is None:
            self.count("tx_dropped_by_fault")
            ls.frames_lost += frame_ms >= 0 and ls.to_controller(index)
            return
        self.seq += 1
        heapq.heappush(self.outq, (release if ls.started else t_s, self.seq, buf, index, frame_ms))

    def flush(self) -> None:
        """Send what is due. Lockstep: at t = 0 only when offering; after a frame that reached the controller,
        nothing until its answer (``receive``)."""
        ls = self.lockstep
        if ls.gates_output():
            return
        now = self.now()
        while self.outq and self.outq[0][0] <= now:
            _, _, buf, index, frame_ms = heapq.heappop(self.outq)
            if index >= len(self.endpoints):
                continue
            self.endpoints[index].send_bytes(buf)
            if frame_ms >= 0 and ls.to_controller(index):
                ls.frame_sent(frame_ms)
                if ls.holding():
                    return

    def send(self, msg: Any, ep: Endpoint) -> None:
        """Reply on the endpoint a request came from (through the downlink faults)."""
        self.queue(ep.pack(msg), self.endpoints.index(ep), msg.get_type())
        self.flush()

    def relay(self, ap: Autopilot) -> None:
        """What the autopilot says: STATUSTEXT (PX4 with events: to ground stations only), and its other messages
        (PX4's EVENTs, CURRENT_EVENT_SEQUENCE) to every link."""
        gcs, t_s = self.gcs_heard, self.now()
        while ap.statustext:
            severity, text = ap.statustext.popleft()
            for i, ep in enumerate(self.endpoints):
                if gcs is None or t_s - gcs.get(i, -math.inf) <= GCS_TIMEOUT_S:
                    self.queue(ep.pack(ep.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50])),
                               i, "STATUSTEXT")  # fmt: skip
        sender = getattr(ap, "px4_events", None)
        if sender is not None:
            sender.current_sequence(t_s)
        while ap.frames:
            frame = ap.frames.popleft()
            for i, ep in enumerate(self.endpoints):
                self.queue(ep.pack(frame), i, frame.get_type())
        self.flush()

    def gcs_heartbeat(self, ep: Endpoint) -> None:
        """A ground station's HEARTBEAT came on ``ep`` (PX4 with events: it gets STATUSTEXT for a while)."""
        if self.gcs_heard is not None:
            self.gcs_heard[self.endpoints.index(ep)] = self.now()

    # ---- the uplink ----------------------------------------------------------------------------------------
    def poll(self) -> None:
        """Read every endpoint into the uplink's queue. For lockstep, a setpoint for us answers frames as it
        arrives, before the uplink's faults (lost or delayed, the controller has spoken), and even one this mode
        rejects (ArduPilot before GUIDED): the frames up to its stamp (``time_boot_ms``, the vehicle time it
        answers). A controller with nothing to fly (its failsafe has acted) answers with SYSTEM_TIME, stamped
        alike: the simulation steps on in lockstep and the autopilot's own offboard-loss failsafe acts in simulated
        time."""
        ls, t_s = self.lockstep, self.now()
        for i, ep in enumerate(self.endpoints):
            for msg in ep.poll():
                kind = msg.get_type()
                if (kind == "SET_ATTITUDE_TARGET" and msg.target_system in (0, self.sysid)) or \
                        (kind == "SYSTEM_TIME" and i in ls.controller_eps):  # fmt: skip
                    ls.answer(int(msg.time_boot_ms), i, t_s)
                release = self.uplink.release_time(t_s, f"{i}/{kind}")
                if release is None:
                    self.count("rx_dropped_by_fault")
                    continue
                self.seq += 1
                heapq.heappush(self.inq, (release if ls.started else t_s, self.seq, msg, i))

    def due(self) -> Iterator[tuple[Any, Endpoint]]:
        """What the uplink has delivered by now, in order, with the endpoint it came on."""
        while self.inq and self.inq[0][0] <= self.now():
            _, _, msg, i = heapq.heappop(self.inq)
            if i < len(self.endpoints):
                yield msg, self.endpoints[i]

    def route(self, msg: Any, ep: Endpoint) -> bool:
        """MAVLink routing between the endpoints, as the autopilots do between their links (a ground station on
        one, a companion computer on another): each source is learnt on the endpoint it came from; a message
        addressed to a system/component learnt elsewhere goes there, a broadcast (no target, or target 0) to all
        the other endpoints. True when the message is (also) for this vehicle's autopilot."""
        self.routes[(msg.get_srcSystem(), msg.get_srcComponent())] = ep
        if len(self.endpoints) < 2:
            return True
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        ours = ts in (0, self.sysid) and tc in (0, COMPID)
        if ours and ts == self.sysid and tc == COMPID:
            return True
        buf = bytes(msg.get_msgbuf())
        routed = False
        for j, other in enumerate(self.endpoints):
            if other is ep:
                continue
            seen = [k for k, e in self.routes.items() if e is other]
            if ts == 0 or any(k[0] == ts and tc in (0, k[1]) for k in seen):
                self.count("routed")
                self.queue(buf, j, msg.get_type())
                routed = True
        if not ours and not routed:
            self.count("rx_wrong_target")  # for no one this vehicle knows: dropped, as the autopilots do
        return ours
