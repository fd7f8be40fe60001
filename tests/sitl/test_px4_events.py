"""The PX4 flavour speaks PX4 v1.15's events (``sitl.px4_events``): the arming-check reports of the real SIH's boot,
"Arming denied: Resolve system health failures first" on each refusal, flight events, CURRENT_EVENT_SEQUENCE and
REQUEST_EVENT; STATUSTEXT only to a link a ground station's HEARTBEAT is heard on; ``px4_statustext`` as before."""

from __future__ import annotations

import itertools
import struct

import pytest
from pymavlink import mavutil
from pymavlink.generator.mavcrc import x25crc

from sitl.px4_events import FIRST_SEQUENCE, KEPT, REPORTS
from tests.sitl.harness import Client, in_process, px4_events, run_for

GCS = Client()
RESOLVE = "Arming denied: Resolve system health failures first"


def command(cmd: int, *params: float) -> object:
    return GCS.msg("command_long", 1, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))


def reports(events: list[tuple[float, str, str, int]]) -> list[tuple[float, list[str]]]:
    """The arming-check reports: (time, the failing checks' names), each between its two summaries."""
    out: list[tuple[float, list[str]]] = []
    for t, name, _, _ in events:
        if name == "commander_arming_check_summary":
            out.append((t, []))
        elif out and name.startswith("check_") and t == out[-1][0]:
            out[-1][1].append(name)
    return out


def test_the_real_boot_reports_its_checks_as_the_real_sih_did() -> None:
    sitl, ep = in_process(autopilot="px4", boot_s=None)
    run_for(sitl, 5.0)
    sitl.handle(command(400, 1), ep)  # refused: TEMPORARILY_REJECTED and the commander's event, nothing more
    assert [m.result for m in ep.of("COMMAND_ACK")] == [1]
    run_for(sitl, 30.0)  # past GPS fusion (33.3 s) and "ready" (34.3 s)
    sitl.handle(command(400, 1), ep)
    run_for(sitl, 2.0)
    ev = px4_events(ep)
    got = reports(ev)
    common = ["check_modes_mission", "check_modes_manual_control", "check_rc_dl_no_dllink"]
    no_position = ["check_modes_local_pos", "check_modes_global_pos"]
    assert [checks for _, checks in got] == [
        ["check_estimator_vert_vel_not_stable", "check_modes_attitude", *no_position, *common],
        ["check_modes_attitude", *no_position, *common],
        ["check_estimator_hor_vel_not_stable", *no_position, *common],
        common,
    ]
    # the checks run at 10 Hz; "ready" at 34.3 s is reported 2 s after the last report (Report's rate limit)
    assert [t for t, _ in got] == pytest.approx([2.0, 4.0, 33.3, 35.3], abs=0.11)
    texts = [text for _, _, text, _ in ev]
    assert texts.count(RESOLVE) == 1 and "No valid global position estimate" in texts
    assert texts[-1] == "Armed by external command" or "Armed by external command" in texts[-12:]
    # the numbers run on from the real PX4's first one and wrap, one per event
    seqs = [s for *_, s in ev]
    assert seqs[0] == FIRST_SEQUENCE and all(b == (a + 1) & 0xFFFF for a, b in itertools.pairwise(seqs))
    assert not ep.of("STATUSTEXT")  # no ground station on this link
    assert sum(len(REPORTS[k]) for k in REPORTS) + 2 == len(ev)


def test_statustext_goes_to_a_ground_station_only_and_the_old_switch_keeps_it_everywhere() -> None:
    sitl, ep = in_process(autopilot="px4")
    sitl.handle(GCS.msg("heartbeat", 6, 8, 0, 0, 4), ep)  # MAV_TYPE_GCS
    sitl.handle(command(176, 1, 6, 0), ep)  # OFFBOARD without setpoints: refused
    assert any("Offboard" in m.text for m in ep.of("STATUSTEXT"))
    assert px4_events(ep)[-1][2] == "Switching to mode 'Offboard' is currently not possible"
    run_for(sitl, 3.5)  # the ground station's HEARTBEAT stopped 3.5 s ago: gone
    n = len(ep.of("STATUSTEXT"))
    sitl.handle(command(176, 1, 6, 0), ep)
    assert len(ep.of("STATUSTEXT")) == n
    old, oep = in_process(autopilot="px4", px4_statustext=True)
    old.handle(command(176, 1, 6, 0), oep)
    run_for(old, 3.5)
    assert any("Offboard" in m.text for m in oep.of("STATUSTEXT")) and not px4_events(oep)
    assert not [m for m in oep.sent if m.get_type().startswith("UNKNOWN_")]


def test_flight_events_and_the_offboard_loss_failsafe() -> None:
    sitl, ep = in_process(autopilot="px4")
    ap = sitl.autopilot
    sp = GCS.msg("set_attitude_target", 0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.8)
    for _ in range(10):
        sitl.handle(sp, ep)
        run_for(sitl, 0.05)
    sitl.handle(command(176, 1, 6, 0), ep)
    sitl.handle(command(400, 1), ep)
    for _ in range(20):
        sitl.handle(sp, ep)
        run_for(sitl, 0.05)
    assert ap.armed and ap.landed_state != 1
    sitl.handle(command(400, 0), ep)  # disarming in the air: refused
    run_for(sitl, 1.5)  # no setpoint for COM_OF_LOSS_T: the failsafe (COM_OBL_RC_ACT 4: land)
    texts = [text for _, _, text, _ in px4_events(ep)]
    assert texts[-4:] == ["Armed by external command", "Takeoff detected", "Disarming denied: not landed",
                          "Failsafe activated: Autopilot disengaged, switching to Land"]  # fmt: skip


def _request(first: int, last: int) -> object:
    payload = struct.pack("<HHBB", first, last, 1, 1)
    header = bytes([0xFD, len(payload), 0, 0, 0, 245, 190]) + (412).to_bytes(3, "little")
    crc = x25crc(header[1:] + payload)
    crc.accumulate([33])
    (msg,) = mavutil.mavlink.MAVLink(None).parse_buffer(header + payload + struct.pack("<H", crc.crc))
    return msg


@pytest.mark.parametrize("boot_s", [0.0])
def test_current_sequence_and_requests_for_events(boot_s: float) -> None:
    sitl, ep = in_process(autopilot="px4", boot_s=boot_s)
    for _ in range(KEPT + 5):
        sitl.handle(command(400, 0), ep)  # disarm when disarmed: accepted, no event
        sitl.handle(command(176, 1, 6, 0), ep)  # refused: one event each
    run_for(sitl, 6.5)
    cur = [m for m in ep.sent if m.get_type() == "UNKNOWN_411"]
    payloads = [bytes(m.get_msgbuf())[10:-2].ljust(3, b"\0") for m in cur]
    assert len(cur) == 3 and payloads[0][2] == 1 and payloads[1][2] == 0  # the first with the reset flag, every 3 s
    seqs = [s for *_, s in px4_events(ep)]
    latest = seqs[-1]
    assert struct.unpack("<H", payloads[-1][:2])[0] == latest
    n = len(ep.sent)
    sitl.handle(_request(latest - 1, latest), ep)  # kept: sent again
    again = [s for *_, s in px4_events(ep)][len(seqs) :]
    assert again == [latest - 1, latest]
    sitl.handle(_request(seqs[0], seqs[0]), ep)  # long gone: RESPONSE_EVENT_ERROR with the oldest kept
    (err,) = [m for m in ep.sent[n:] if m.get_type() == "UNKNOWN_413"]
    seq, oldest, ts, tc, reason = struct.unpack("<HHBBB", bytes(err.get_msgbuf())[10:-2].ljust(7, b"\0"))
    assert (seq, oldest, ts, tc, reason) == (seqs[0], latest - KEPT + 1, 245, 190, 0)
