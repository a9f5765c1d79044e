"""Monte Carlo campaign: reproducible draws, and the Dask cluster gives the process pool's results."""

from __future__ import annotations

import math

import numpy as np
import pytest
from robust_dexterity.sims.hand.gains import nominal_gain
from robust_dexterity.sims.hand.montecarlo import draw_cases, run_monte_carlo

GAINS = {"nominal": nominal_gain()}


def test_draws_are_reproducible_and_inside_the_sets():
    first = draw_cases(5, seed=7, controllers=("a", "b"), duration=1.0)
    again = draw_cases(8, seed=7, controllers=("a", "b"), duration=1.0)
    assert first == again[:10]  # nested: more runs do not change the first ones
    assert len({c.delta for c in first}) == 5
    for case in first:
        assert -0.004 <= case.delta <= 0.005
        assert 0.0365 <= case.initial_pose[1] <= 0.0665
        ic_y = 0.0665 if case.ic == 1 else 0.0365  # drawn around IC1 (even k) or IC2 (odd k)
        assert abs(case.initial_pose[1] - ic_y) <= 0.003 + 1e-12
        assert case.ic == (1 if case.index % 2 == 0 else 2)
    with pytest.raises(ValueError, match="runs"):
        draw_cases(0, seed=0, controllers=("a",), duration=1.0)


def test_dask_local_cluster_equals_process_pool():
    from distributed import Client, LocalCluster

    kwargs = {"seed": 3, "duration": 0.4, "progress": False}
    local = run_monte_carlo(2, GAINS, workers=2, **kwargs)
    with (
        LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        remote = run_monte_carlo(2, GAINS, client=client, **kwargs)
    assert local.backend == "process_pool" and remote.backend == "dask"
    assert local.rows == remote.rows
    assert [r.index for r in local.rows] == [0, 1]
    assert all(r.completed for r in local.rows)
    assert np.isfinite([r.rms_position_error_mm for r in local.rows]).all()


def test_cli_montecarlo_json(tmp_path, capsys):
    import json

    from robust_dexterity.sims.cli import main

    argv = ["hand", "montecarlo", "--runs", "1", "--controllers", "nominal", "--workers", "1"]
    assert main([*argv, "--duration", "0.3", "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["backend"] == "serial"
    assert report["summary"]["nominal"]["runs"] == 1
    low, high = report["summary"]["nominal"]["success_ci99"]
    assert 0.0 <= low <= high <= 1.0
    assert report["ic2_statement"]["verdict"] == "not run"  # C^Delta not in this campaign
    assert (tmp_path / "hand" / "montecarlo.json").exists()
    assert (tmp_path / "hand" / "montecarlo.png").stat().st_size > 10_000  # the figure is drawn
    assert report["figure"].endswith("montecarlo.png")

    # Read back from the file, the same code recomputes the same summary and IC2 statement.
    from robust_dexterity.sims.common import to_jsonable
    from robust_dexterity.sims.hand.montecarlo import result_from_json

    written = json.loads((tmp_path / "hand" / "montecarlo.json").read_text())
    again = to_jsonable(result_from_json(written))
    for key in ("summary", "ic2_statement", "rows", "runs", "controllers"):
        assert again[key] == written[key]


def test_scheduler_address_on_loopback_equals_serial_run():
    """The `--scheduler ADDRESS` path: a TCP scheduler on 127.0.0.1 (in-process workers)."""
    from distributed import LocalCluster

    kwargs = {"seed": 1, "duration": 0.3, "progress": False}
    with LocalCluster(
        n_workers=1, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = run_monte_carlo(1, GAINS, scheduler=cluster.scheduler_address, **kwargs)
    serial = run_monte_carlo(1, GAINS, workers=1, **kwargs)
    assert remote.scheduler.startswith("tcp://127.0.0.1:")
    assert remote.rows == serial.rows


def test_clopper_pearson_interval_and_ic2_verdicts():
    from robust_dexterity.sims.hand.montecarlo import clopper_pearson, ic2_statement
    from robust_dexterity.sims.hand.results import ControllerSummary, Rates

    low, high = clopper_pearson(50, 100)
    assert low < 0.5 < high and high - low < 0.3
    assert clopper_pearson(0, 20)[0] == 0.0 and clopper_pearson(20, 20)[1] == 1.0

    def summary(kept, n):
        ic2 = Rates(n, math.nan, (0.0, 1.0), kept / n, (0.0, 1.0), None)
        return {"delta": ControllerSummary(**vars(ic2), by_ic={"IC2": ic2})}

    assert ic2_statement(summary(0, 40)).verdict == "reproduced"
    assert ic2_statement(summary(40, 40)).verdict == "refuted"
    assert ic2_statement(summary(2, 4)).verdict == "inconclusive"
    assert ic2_statement({}).verdict == "not run"


@pytest.mark.slow
def test_full_campaign_of_1000_contact_simulations(tmp_path):
    """The issue's campaign: >= 1000 contact simulations (334 draws x C^Delta, C^Xi_feas, nominal)
    around IC1 and IC2. Hours on 2 cores; run by hand or with `pytest -m slow`."""
    from robust_dexterity.sims.hand.gains import controller_gain

    gains = {name: controller_gain(name, tmp_path)[0] for name in ("delta", "feas", "nominal")}
    report = run_monte_carlo(334, gains, seed=0, duration=4.0, progress=False)
    assert len(report.rows) >= 1000
    for name, s in report.summary.items():
        low, high = s.success_ci99
        assert high - low < 0.2, name  # the interval is informative at this size
        assert s.by_ic["IC1"].runs == 167 and s.by_ic["IC2"].runs == 167
    assert report.ic2_statement.verdict in ("reproduced", "refuted", "inconclusive")


# ---- Ctrl-C and unreachable schedulers (issue 13) ------------------------------------------------


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc; zombies count as gone)."""
    import os

    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents.setdefault(int(fields[1]), []).append(int(entry))
    found, todo = set(), [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _alive(pids) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.add(pid)
        except OSError:
            pass
    return alive


def _interrupt_campaign(tmp_path, presses: int):
    """A real `rdex hand montecarlo` with a real 2-worker process pool, interrupted by a real
    SIGINT to its process group (what Ctrl-C in a terminal does) once the workers are busy."""
    import os
    import signal
    import subprocess
    import sys
    import time

    old = tmp_path / "hand" / "montecarlo.json"
    old.parent.mkdir(parents=True)
    old.write_text('{"earlier": "complete campaign"}\n')
    argv = [sys.executable, "-m", "robust_dexterity.sims.cli", "hand", "montecarlo"]
    argv += ["--runs", "20", "--workers", "2", "--controllers", "nominal", "--duration", "1.5"]
    proc = subprocess.Popen(
        [*argv, "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while len(_descendants(proc.pid)) < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the pool never started"
            time.sleep(0.05)
        time.sleep(1.5)  # the workers are inside their first simulations
        workers = _descendants(proc.pid)
        assert proc.poll() is None, "the campaign ended before the interrupt"
        start = time.monotonic()
        for _ in range(presses):
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.2)
        out, err = proc.communicate(timeout=30)
        elapsed = time.monotonic() - start
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    time.sleep(0.2)
    return proc.returncode, elapsed, out, err, _alive(workers), old.read_text()


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_stops_the_pool_at_once_and_writes_nothing(tmp_path, presses):
    code, elapsed, out, err, orphans, old = _interrupt_campaign(tmp_path, presses)
    assert code == 130, err
    assert elapsed < 3.0, f"took {elapsed:.1f} s to stop"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rdex hand montecarlo: interrupted:"), err
    assert "Traceback" not in err and out == ""
    assert orphans == set(), f"worker processes left running: {orphans}"
    assert old == '{"earlier": "complete campaign"}\n'
    assert sorted(p.name for p in (tmp_path / "hand").iterdir()) == ["montecarlo.json"]


def test_unreachable_scheduler_is_one_line_within_seconds(tmp_path, capsys):
    import time

    from robust_dexterity.sims.cli import main

    start = time.monotonic()
    argv = ["hand", "montecarlo", "--runs", "1", "--controllers", "nominal"]
    code = main([*argv, "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path)])
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert elapsed < 15.0
    assert err.startswith(
        "rdex hand montecarlo: error: cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"
    )
    assert "--scheduler" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "hand" / "montecarlo.json").exists()


_DASK_INTERRUPT = """
import os, signal, threading, time
from distributed import Client, LocalCluster
from robust_dexterity.sims.hand.gains import nominal_gain
from robust_dexterity.sims.hand.montecarlo import MonteCarloInterrupted, run_monte_carlo

with (
    LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    as cluster,
    Client(cluster) as client,
):
    threading.Timer(1.5, os.kill, (os.getpid(), signal.SIGINT)).start()
    start = time.monotonic()
    try:
        run_monte_carlo(12, {"nominal": nominal_gain()}, duration=1.0, client=client, progress=False)
    except MonteCarloInterrupted as stop:
        elapsed = time.monotonic() - start
        deadline = time.monotonic() + 10
        while cluster.scheduler.tasks and time.monotonic() < deadline:
            time.sleep(0.1)
        print(stop.done, stop.total, round(elapsed, 2), len(cluster.scheduler.tasks))
"""


def test_ctrl_c_on_dask_cancels_the_pending_futures():
    """A real SIGINT to a process running a Dask campaign: MonteCarloInterrupted, and the
    scheduler holds no task of the campaign afterwards. In its own process: run inside the
    shared pytest process after the hand CLI tests, the signal once never reached Python (cause
    not found; alone it always did)."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", _DASK_INTERRUPT], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    done, total, elapsed, left = out.stdout.split()
    assert int(total) == 12 and int(done) < 12
    assert float(elapsed) < 4.0  # from the campaign's start, the SIGINT came at 1.5 s
    assert int(left) == 0  # nothing left queued on the cluster
