"""PX4's events (MAVLink EVENT) as the built-in SITL's PX4 flavour sends them, in place of STATUSTEXT.

PX4 v1.15 reports its arming checks, arming refusals and flight events as events of the libevents protocol, and
sends STATUSTEXT only on links where a ground station (a HEARTBEAT of MAV_TYPE_GCS) is heard
(``mavlink/streams/STATUSTEXT.hpp``: ``is_gcs_connected()``): the offboard link of a companion computer gets no
STATUSTEXT at all. What it sends there, recorded from the real PX4 v1.15.4 SIH SITL with the project's decoder
(``pvtol_mav.link.px4_events``, two cold boots, ``docs/fidelity.md``):

- the arming-check report (``HealthAndArmingChecks/Common.cpp``, ``Report::report``) whenever the checks' results
  change, at most every 2 s (``_min_reporting_interval``): ``commander_arming_check_summary``, one event per
  failing check (``check_modes_global_pos`` "No valid global position estimate", ...), ``commander_health_summary``;
- on each refused arming ``commander_arm_denied_resolve_failures`` "Arming denied: Resolve system health failures
  first" (``Commander::arm``), nothing else; "Armed by external command", "Takeoff detected", ...;
- CURRENT_EVENT_SEQUENCE every 3 s (``mavlink_events.cpp``, ``current_sequence_interval``), the first with the
  reset flag; REQUEST_EVENT is answered from the last events kept, else RESPONSE_EVENT_ERROR.

The texts come from PX4's event metadata: the subset the built-in sends is in the repository
(``pvtol_mav/link/px4_events_v1_15.json``, same format as the build's ``events/all_events.json``);
``python -m sitl.px4_events ALL_EVENTS.json.xz`` writes it again from a PX4 build.
"""

from __future__ import annotations

import argparse
import json
import lzma
from collections import deque
from pathlib import Path
from typing import Any

from pvtol_mav.link.px4_events import (
    BUNDLED_METADATA,
    RawMessage,
    current_event_sequence_frame,
    event_catalog,
    event_frame,
    response_event_error_frame,
)

# log levels (external | internal << 4) as PX4 sends each event (events::Log in its source; the captured frames)
LEVELS: dict[str, int] = {
    "commander_arming_check_summary": 0x88,  # Protocol
    "commander_health_summary": 0x88,
    "check_estimator_vert_vel_not_stable": 0x33,  # Error
    "check_estimator_hor_vel_not_stable": 0x33,
    "check_modes_attitude": 0x22,  # Critical
    "check_modes_local_pos": 0x33,
    "check_modes_global_pos": 0x33,
    "check_modes_mission": 0x66,  # Info
    "check_modes_manual_control": 0x44,  # Warning
    "check_rc_dl_no_dllink": 0x66,
    "check_modes_offboard_signal": 0x33,
    "commander_arm_denied_resolve_failures": 0x62,  # {Critical, LogInternal::Info}
    "commander_disarm_denied_not_landed": 0x62,
    "commander_modeswitch_not_avail": 0x62,
    "commander_armed_by": 0x66,
    "commander_disarmed_by": 0x66,
    "commander_takeoff_detected": 0x66,
    "commander_landing_detected": 0x66,
    "commander_failsafe_enter_generic": 0x42,  # {Critical, LogInternal::Warning} (failsafe/framework.cpp)
}
# PX4's enums (all_events.json): arm_disarm_reason_t, navigation_mode_t, failsafe_action_t
EXTERNAL_COMMAND, LANDING, AUTO_PREFLIGHT, FAILSAFE = 4, 6, 7, 14
NAVIGATION_MODE = {"MANUAL": 0, "ALTCTL": 1, "POSCTL": 2, "AUTO.LOITER": 4, "OFFBOARD": 7, "STABILIZED": 8,
                   "AUTO.LAND": 11}  # fmt: skip
FAILSAFE_ACTION = {"POSCTL": 2, "ALTCTL": 3, "STABILIZED": 4, "AUTO.LOITER": 5, "AUTO.LAND": 7, None: 9}
# the first sequence number PX4's mavlink link sends (events.h: initial_event_sequence 65525, two events before
# the link is up; seen in every capture): the numbers wrap within the boot, as PX4's do
FIRST_SEQUENCE = 65527
CURRENT_SEQUENCE_S = 3.0
KEPT = 20  # events kept for REQUEST_EVENT
REPORT_INTERVAL_S = 2.0  # Report's _min_reporting_interval

# The arming-check reports of the real SIH's boot, as sent (event, its packed arguments in hex): the checks
# failing at each stage with their modes and health component (sitl.boot.PX4_STAGES says when), between the
# summaries of errors, warnings and the modes that can arm / run.
_COMMON_CHECKS = (("check_modes_mission", "0800000014"), ("check_modes_manual_control", "ffffffff07"),
                  ("check_rc_dl_no_dllink", "ffffffff0c"))  # fmt: skip
_NO_POSITION = (("check_modes_local_pos", "7c007e0014"), ("check_modes_global_pos", "3800000014"))
REPORTS: dict[str, tuple[tuple[str, str], ...]] = {
    "vertical velocity unstable": (
        ("commander_arming_check_summary", "000000120080000000802b0180802b0180"),
        ("check_estimator_vert_vel_not_stable", "7ed07e0011"), ("check_modes_attitude", "7ed07e0014"),
        *_NO_POSITION, *_COMMON_CHECKS, ("commander_health_summary", "0002080228"),
    ),
    "no attitude": (
        ("commander_arming_check_summary", "000000100080000000802b0180802b0180"),
        ("check_modes_attitude", "7ed07e0014"), *_NO_POSITION, *_COMMON_CHECKS,
        ("commander_health_summary", "0002080228"),
    ),
    "horizontal velocity unstable": (
        ("commander_arming_check_summary", "000000120080000000802b0180807b0180"),
        ("check_estimator_hor_vel_not_stable", "7ed07e0011"), *_NO_POSITION, *_COMMON_CHECKS,
        ("commander_health_summary", "000a080228"),
    ),
    "ready": (
        ("commander_arming_check_summary", "000000000080000000b07b7f80b07b7f80"), *_COMMON_CHECKS,
        ("commander_health_summary", "000a080228"),
    ),
}  # fmt: skip
EVENTS = tuple(LEVELS)


class EventSender:
    """PX4's events on the way out, into ``out`` (messages for every link): the sequence numbers, the last events
    kept, CURRENT_EVENT_SEQUENCE, and the arming-check reports at most every ``REPORT_INTERVAL_S``."""

    def __init__(self, out: deque[Any]) -> None:
        self.catalog = event_catalog("")
        self.out = out
        self.sequence = FIRST_SEQUENCE  # the next event's
        self.kept: deque[tuple[int, RawMessage]] = deque(maxlen=KEPT)
        self._next_current_s = 0.0
        self._reset_said = False
        self._reported: str | None = None
        self._last_report_s = -float("inf")

    def send(self, t_s: float, name: str, *args: Any) -> None:
        """The event ``name`` with its arguments (numbers; enums by value), as ``events::send``."""
        eid = self.catalog.event_id(name)
        self._send(t_s, eid, LEVELS[name], self.catalog.pack_arguments(eid, args))

    def _send(self, t_s: float, event_id: int, levels: int, arguments: bytes) -> None:
        seq = self.sequence
        self.sequence = (seq + 1) & 0xFFFF
        frame = event_frame(event_id, round(t_s * 1000.0), seq, levels, arguments)
        self.kept.append((seq, frame))
        self.out.append(frame)

    def checks(self, t_s: float, report: str | None) -> None:
        """The arming checks' results now (a key of ``REPORTS``): reported when they differ from the last report,
        once ``REPORT_INTERVAL_S`` has passed since it."""
        if report is None or report == self._reported or t_s - self._last_report_s < REPORT_INTERVAL_S:
            return
        for name, args in REPORTS[report]:
            self._send(t_s, self.catalog.event_id(name), LEVELS[name], bytes.fromhex(args))
        self._reported, self._last_report_s = report, t_s

    def current_sequence(self, t_s: float) -> None:
        """CURRENT_EVENT_SEQUENCE (the latest event's number) when due: at once with the reset flag, then every
        ``CURRENT_SEQUENCE_S``."""
        if t_s < self._next_current_s:
            return
        self._next_current_s = t_s + CURRENT_SEQUENCE_S
        self.out.append(current_event_sequence_frame((self.sequence - 1) & 0xFFFF, reset=not self._reset_said))
        self._reset_said = True

    def answer(self, source: tuple[int, int], first: int, last: int) -> list[RawMessage]:
        """REQUEST_EVENT from ``source`` for ``first``..``last`` (wrapping): each event kept, else the error
        with the oldest one kept after it (``SendProtocol::handle_request_event``)."""
        kept = dict(self.kept)
        out: list[RawMessage] = []
        seq = first
        for _ in range(((last - first) & 0xFFFF) + 1):
            if seq in kept:
                out.append(kept[seq])
            else:
                after = [s for s in kept if s != seq]
                oldest = min(after, key=lambda s: (s - seq) & 0xFFFF) if after else (self.sequence - 1) & 0xFFFF
                out.append(response_event_error_frame(source, seq, oldest))
            seq = (seq + 1) & 0xFFFF
        return out


def subset(doc: dict[str, Any], names: tuple[str, ...] = EVENTS) -> dict[str, Any]:
    """PX4's event metadata ``doc`` (all_events.json) cut down to the PX4 events ``names`` and the enums they use."""
    comp = doc["components"]["1"]
    groups: dict[str, Any] = {}
    used: set[str] = set()
    for gname, group in comp["event_groups"].items():
        events = {k: e for k, e in group["events"].items() if e.get("name") in names}
        if events:
            groups[gname] = {**{k: v for k, v in group.items() if k != "events"}, "events": events}
            used |= {str(a.get("type", "")).removeprefix("px4::") for e in events.values()
                     for a in e.get("arguments", [])}  # fmt: skip
    found = {e["name"] for g in groups.values() for e in g["events"].values()}
    if found != set(names):
        raise ValueError(f"not in the metadata: {', '.join(sorted(set(names) - found))}")
    enums = {k: v for k, v in comp.get("enums", {}).items() if k in used}
    return {"version": doc.get("version", 2),
            "components": {"1": {"namespace": comp["namespace"], "enums": enums, "event_groups": groups}}}  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="write the bundled PX4 event metadata from a PX4 build's")
    ap.add_argument("metadata", help="build/px4_sitl_default/events/all_events.json(.xz)")
    ap.add_argument("--out", default=str(BUNDLED_METADATA))
    args = ap.parse_args(argv)
    raw = Path(args.metadata).read_bytes()
    doc = json.loads(lzma.decompress(raw) if args.metadata.endswith(".xz") else raw)
    Path(args.out).write_text(json.dumps(subset(doc), indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
