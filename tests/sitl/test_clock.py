"""The SITL's clock: speed-up runs simulated time N times wall time; lockstep advances one frame per setpoint,
so that a flight is repeatable to the bit."""

from __future__ import annotations

import itertools
import time

import pytest

from pvtol_mav.procs import free_port
from sitl.sensors import PRESETS
from tests.sitl.harness import in_process, observer, sitl_process, wait_for

pytestmark = pytest.mark.integration


class _FakeClock:
    """Stands in for ``time`` in the SITL's runner: the clock moves only when the runner sleeps, so that pacing is
    measured without any machine's speed in it."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.now += max(0.0, s)


def test_speedup_paces_simulated_time_at_n_times_wall_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """--speedup 10: 10 s of simulated time take 1 s of the runner's clock (to one 50 ms pacing slice), and
    time_boot_ms is the simulated time. The achieved factor on a real machine is a benchmark
    (``python -m benchmarks.sitl_rtf``), not a test: a busy machine only slows it."""
    import sitl.runner as runner

    clock = _FakeClock()
    monkeypatch.setattr(runner, "time", clock)
    sitl, ep = in_process(speedup=10.0, sensors=PRESETS["none"])
    wall0 = clock.now
    sitl.run(duration_s=10.0)
    assert sitl.t_s == pytest.approx(10.0, abs=sitl.dt_s)
    assert clock.now - wall0 == pytest.approx(1.0, abs=0.05)
    last = ep.of("ATTITUDE")[-1]
    assert last.time_boot_ms == pytest.approx(1000.0 * sitl.t_s, abs=25)  # simulated, not wall, milliseconds


def test_a_sitl_process_never_runs_ahead_of_its_speedup() -> None:
    """The process paces itself: over 2 s of wall time at --speedup 10 simulated time advances, and by no more
    than the speed-up allows (a busy machine can only make it slower; 25 % for the observer's own delays)."""
    port = free_port()
    conn = observer(f"udpin:127.0.0.1:{port}")
    with sitl_process("--connect", f"udpout://127.0.0.1:{port}", "--speedup", "10"):
        wait_for(conn, "ATTITUDE", 30.0)
        first = _latest(conn, "ATTITUDE")
        t0 = time.monotonic()
        time.sleep(2.0)
        last = _latest(conn, "ATTITUDE")
        wall = time.monotonic() - t0
    sim = (last.time_boot_ms - first.time_boot_ms) / 1000.0
    assert 0.0 < sim <= 10.0 * 1.25 * wall


def _latest(conn, kind: str):  # type: ignore[no-untyped-def]
    """The newest message of ``kind`` waiting on the socket (the backlog drained)."""
    newest = None
    while (m := conn.recv_match(type=kind, blocking=False)) is not None:
        newest = m
    return newest if newest is not None else wait_for(conn, kind, 30.0)


def _lockstep_flight(seconds_sim: float) -> list[tuple[int, float, float]]:
    """A controller answering every LOCAL_POSITION_NED with one SET_ATTITUDE_TARGET (P-D on altitude)."""
    port = free_port()
    conn = observer(f"udpin:127.0.0.1:{port}")
    samples: list[tuple[int, float, float]] = []
    with sitl_process("--connect", f"udpout://127.0.0.1:{port}", "--lockstep", "--speedup", "0",
                      "--sensors", "none", "--seed", "3"):  # fmt: skip
        hover = 0.4903  # the SIH quad: SIH_MASS g / (4 SIH_T_MAX)
        commanded = False
        t_first = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            m = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)
            if m is None:
                continue
            if t_first is None:
                t_first = m.time_boot_ms
            up, v_up = -m.z, -m.vz
            if not commanded and m.time_boot_ms - t_first >= 1000:
                # in lockstep a frame's inputs are what arrived up to its setpoint: commands go first
                conn.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
                conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                commanded = True
            thrust = min(0.9, max(0.0, hover * (1 + 0.3 * (1.0 - up) - 0.4 * v_up))) if commanded else 0.0
            conn.mav.set_attitude_target_send(m.time_boot_ms, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, thrust)
            if commanded:
                samples.append((m.time_boot_ms, round(m.z, 6), round(m.vz, 6)))
            if m.time_boot_ms - t_first >= seconds_sim * 1000:
                break
    return samples


def test_lockstep_is_one_frame_per_setpoint_and_repeatable() -> None:
    a = _lockstep_flight(6.0)
    b = _lockstep_flight(6.0)
    steps = {t2 - t1 for (t1, _, _), (t2, _, _) in itertools.pairwise(a)}
    assert steps == {20}  # no frame skipped: physics waited for each setpoint
    assert min(z for _, z, _ in a) < -0.9  # it flew (to 1 m)
    # the same flight twice, to the bit
    assert a[0][0] == b[0][0] and len(a) > 200
    assert a == b


def test_lockstep_holds_each_frame_until_a_setpoint_stamped_with_its_time() -> None:
    """With 50 ms of latency each way the frames still come one at a time, each answered before the next: nothing
    more is sent until the answer, a setpoint stamped with an earlier time answers nothing, and no frame is
    skipped. (What arrives within a quiet wait is checked, never how fast: a held SITL sends nothing however
    long it is waited for.)"""
    port = free_port()
    conn = observer(f"udpin:127.0.0.1:{port}")

    def answer(ms: int) -> None:
        conn.mav.set_attitude_target_send(ms, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)

    def next_frame(after: int = -1) -> int:
        """The next frame newer than ``after`` (the t = 0 one may have been offered again meanwhile)."""
        return int(wait_for(conn, "LOCAL_POSITION_NED", 30.0, lambda m: m.time_boot_ms > after).time_boot_ms)

    with sitl_process("--connect", f"udpout://127.0.0.1:{port}", "--lockstep", "--lockstep-timeout", "30",
                      "--speedup", "0", "--latency-ms", "50", "--sensors", "none", "--seed", "3"):  # fmt: skip
        answer(next_frame())  # the frame at t = 0 starts the clock
        frames = [next_frame(0)]
        for _ in range(60):
            answer(frames[-1])
            frames.append(next_frame(frames[-1]))
        assert frames[0] == 20  # the first frame made after t = 0: none skipped while it was on its way
        assert {b - a for a, b in itertools.pairwise(frames)} == {20}
        # held: nothing at all until the answer
        assert conn.recv_match(blocking=True, timeout=0.5) is None
        answer(frames[-1] - 20)  # stale: the frame before
        assert conn.recv_match(blocking=True, timeout=0.5) is None
        answer(frames[-1])
        assert next_frame(frames[-1]) == frames[-1] + 20


def test_lockstep_free_start_runs_until_the_first_setpoint_then_holds() -> None:
    port = free_port()
    conn = observer(f"udpin:127.0.0.1:{port}")
    with sitl_process("--connect", f"udpout://127.0.0.1:{port}", "--lockstep", "--lockstep-free-start", "20",
                      "--lockstep-timeout", "30", "--sensors", "none", "--seed", "3"):  # fmt: skip
        first = wait_for(conn, "LOCAL_POSITION_NED", 30.0)
        later = wait_for(conn, "LOCAL_POSITION_NED", 30.0, lambda m: m.time_boot_ms >= first.time_boot_ms + 1000)
        conn.mav.set_attitude_target_send(later.time_boot_ms, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
        # engaged: the frames still on the wire, then nothing until the newest is answered
        newest = later.time_boot_ms
        while (m := conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)) is not None:
            newest = max(newest, m.time_boot_ms)
        conn.mav.set_attitude_target_send(newest, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
        assert wait_for(conn, "LOCAL_POSITION_NED", 30.0, lambda m: m.time_boot_ms > newest).time_boot_ms == newest + 20
