"""Campaigns on Dask distributed: a real LocalCluster of two workers, a scheduler and a worker started as separate
processes (``dask scheduler``, ``dask worker``), a worker killed mid-flight (its flight run again, once, and
counted), the summary independent of the worker count. Flights are lockstep (a few seconds each); every process
started here is stopped at the end, and the SITLs of a killed worker stop by themselves (they watch their parent)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cloudpickle
import psutil
import pytest

from pvtol_mav.batch.campaign import FlightOutcome, campaign_seeds, draw_faults, fly_one, judge, run_campaign, summary
from pvtol_mav.batch.cluster import Progress, connect, run_tasks
from pvtol_mav.procs import free_port, start_child, stop_process

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import this test module


def _fake_flight(seed: int, speedup: float, lockstep: bool) -> FlightOutcome:
    """A deterministic stand-in for a flight: the outcome is a function of the seed alone."""
    f = draw_faults(seed)
    out = FlightOutcome(seed, asdict(f), landed=True, disarmed=f.loss < 0.2, max_up_m=1.0 if f.gust_m_s > 0.3 else 0)
    out.max_excursion_m, out.wall_s = f.loss * 10, time.monotonic()  # wall time differs run to run: never summed
    judge(out)
    return out


def _sitls_left(seeds: list[int]) -> list[psutil.Process]:
    """The SITL processes of these flights still running (an orphan's parent is init: found by its seed)."""
    left = []
    for p in psutil.process_iter(["cmdline"]):
        cmd = p.info["cmdline"] or []
        if "sitl" in cmd and "--summary" in cmd and "--seed" in cmd:
            seed = cmd[cmd.index("--seed") + 1]
            if seed.isdigit() and int(seed) in seeds:
                left.append(p)
    return left


def _wait_no_sitl_left(seeds: list[int], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while _sitls_left(seeds) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _sitls_left(seeds), "SITL processes left running"


def test_the_verdict_counts_flights_that_never_flew() -> None:
    base = {"landed": True, "disarmed": True}
    flown = FlightOutcome(1, {}, max_up_m=1.0, **base)
    never = FlightOutcome(2, {}, max_up_m=0.02, **base)
    broke = FlightOutcome(3, {}, max_up_m=1.0, breach_m=1.5, **base)
    for r in (flown, never, broke):
        judge(r)
    assert (flown.verdict, never.verdict, broke.verdict) == ("pass", "not_flown", "fail")
    s = summary([flown, never, broke])
    assert (s["passed"], s["not_flown"], s["failed"]) == (1, 1, 1)


def test_the_summary_is_the_same_whatever_the_worker_count() -> None:
    one = run_campaign(12, 3, workers=1, flight=_fake_flight)
    two = run_campaign(12, 3, workers=2, flight=_fake_flight)
    assert [r.seed for r in two] == campaign_seeds(12, 3)  # sorted by seed, whatever order they finished in
    assert summary(one) == summary(two)
    assert {r.wall_s for r in one} != {r.wall_s for r in two}  # the rows' wall times differ; the summary has none


@pytest.mark.integration
def test_campaign_on_a_local_cluster_of_two_workers_flies_as_on_one() -> None:
    """Real flights (loss, latency, jitter, gusts from each seed) in lockstep: on one worker and on two, each flight
    the same to the last bit of its figures, so the summary is the same."""
    seen: list[Progress] = []
    one = run_campaign(2, 5, workers=1)
    two = run_campaign(2, 5, workers=2, progress=lambda p: seen.append(Progress(**vars(p))))
    assert [r.seed for r in two] == campaign_seeds(2, 5)
    for r in one + two:
        assert r.error == "" and r.verdict == "pass" and r.attempts == 1, r
        assert r.faults["loss"] > 0 and r.faults["latency_s"] > 0 and r.faults["jitter_s"] > 0
    figures = [(r.max_excursion_m, r.max_up_m, r.hover_rms_lateral_m, r.failsafes, r.autopilot_failsafes) for r in one]
    assert figures == [(r.max_excursion_m, r.max_up_m, r.hover_rms_lateral_m, r.failsafes, r.autopilot_failsafes)
                       for r in two]  # fmt: skip
    assert summary(one) == summary(two)
    assert seen[-1].done == 2 and seen[-1].running == 0
    assert max(p.running for p in seen) >= 1  # the progress saw flights running
    _wait_no_sitl_left(campaign_seeds(2, 5))


@pytest.fixture
def scheduler_by_hand() -> Iterator[str]:
    """``dask scheduler`` and one ``dask worker`` as separate processes; both stopped (with their children)."""
    port = free_port(socket.SOCK_STREAM)
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="1")
    sched = start_child([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                         "--no-dashboard"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL)  # fmt: skip
    worker = start_child([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-dashboard",
                          "--host", "127.0.0.1"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        yield address
    finally:
        for proc in (worker, sched):
            children = psutil.Process(proc.pid).children(recursive=True) if proc.poll() is None else []
            stop_process(proc, 10.0)
            for c in children:
                if c.is_running():
                    c.kill()
        _wait_no_sitl_left(campaign_seeds(2, 7))


@pytest.mark.integration
def test_campaign_on_a_scheduler_started_as_a_separate_process(scheduler_by_hand: str, tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "pvtol_mav", "campaign", "-n", "2", "--seed", "7", "--scheduler", scheduler_by_hand,
           "--out", str(tmp_path)]  # fmt: skip
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=180)
    summ = json.loads((tmp_path / "summary.json").read_text())
    run = json.loads((tmp_path / "run.json").read_text())
    assert summ["flights"] == 2 and summ["errors"] == 0 and summ["not_flown"] == 0, p.stdout + p.stderr
    assert run["scheduler"] == scheduler_by_hand
    assert p.stdout.count("| 7000") == 1 and p.stdout.count("| 7001") == 1  # rows streamed as they finished


@pytest.mark.integration
def test_a_tiny_campaign_keeps_dask_quiet_and_shuts_down_without_a_traceback(tmp_path: Path) -> None:
    """Piped, without -v: the rows and the summary on stdout, and on stderr no progress bar, none of Dask's INFO
    lines (41 of them before) and no CommClosedError traceback at shutdown."""
    cmd = [sys.executable, "-m", "pvtol_mav", "campaign", "-n", "1", "--seed", "3", "--workers", "1"]
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert '"flights": 1' in p.stdout, p.stdout + p.stderr
    assert "Traceback" not in p.stderr and "CommClosedError" not in p.stderr, p.stderr
    assert not [line for line in p.stderr.splitlines() if "distributed" in line or " INFO " in line], p.stderr


def _executing(dask_worker: Any) -> list[str]:
    """The keys a worker is running now (``Client.run`` passes the worker as ``dask_worker``)."""
    return [str(ts.key) for ts in dask_worker.state.executing]


@pytest.mark.integration
def test_a_worker_killed_mid_flight_has_its_flight_run_again_once_and_counted() -> None:
    killed: dict[str, int] = {}
    lock = threading.Lock()
    seeds = campaign_seeds(3, 9)
    with connect(workers=2) as client:
        pids = client.run(os.getpid)

        def kill_one(p: Progress) -> None:
            with lock:
                if killed or p.running == 0:
                    return
                # a flight that has started on its worker (``processing`` also lists those only queued there: killing
                # that worker then moves them unstarted, and nothing counts as run again) and whose start has reached
                # this client (a worker killed before its start event left it would be counted as tried once)
                busy = [(addr, [k for k in keys if k in p.started]) for addr, keys in client.run(_executing).items()]
                busy = [(addr, keys) for addr, keys in busy if keys]
                if not busy:
                    return
                addr, keys = busy[0]
                killed[str(keys[0])] = pids[addr]
                os.kill(pids[addr], signal.SIGKILL)

        results = list(run_tasks(client, fly_one, seeds, lambda s: (s, 3.0, True), name="flight", progress=kill_one,
                                 progress_every_s=0.1))  # fmt: skip
    assert killed, "no flight was seen running"
    assert len(results) == 3 and {r.item for r in results} == set(seeds)
    retried = [r for r in results if r.attempts > 1]
    assert len(retried) == 1 and retried[0].attempts == 2  # run again once, and counted
    assert all(r.error == "" for r in results), [r.error for r in results]
    assert all(r.value.verdict != "not_flown" for r in results)
    _wait_no_sitl_left(seeds)
