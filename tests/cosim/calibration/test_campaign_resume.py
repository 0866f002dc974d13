"""A campaign killed (SIGKILL) in the middle resumes, redoes only the missing runs, and writes the
same report as an uninterrupted one; the killed campaign's workers do not outlive it."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.calibration import campaign as cp
from cosim.calibration.executor import RunStore, SerialExecutor, run_key
from cosim.calibration.report import report_body

ROOT = Path(__file__).resolve().parents[3]


def _cmd(out, *extra):
    return [sys.executable, "-m", "cosim.calibration.campaign", "--runner", "synthetic", "--preset", "tiny",
            "--out", str(out), "--no-progress", "--no-figures", *extra]


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_resume_after_kill_gives_the_same_report(tmp_path):
    ref = tmp_path / "ref"
    cp.run_campaign(cp.CampaignConfig(out=str(ref), runner="synthetic", preset="tiny", figures=False,
                                      **cp.PRESETS["tiny"]), SerialExecutor(progress=False), log=lambda m: None)
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(_cmd(out, "--workers", "2", "--synthetic-delay", "0.5"), cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = out / "runs"
    t0 = time.time()
    try:
        while time.time() - t0 < 120:
            if runs.is_dir() and len(list(runs.glob("*.json"))) >= 14:
                break
            assert p.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.05)
    finally:
        p.kill()
        p.wait()
    store = RunStore(out)
    before = set(store.keys())
    assert 14 <= len(before) < 40 and not (out / "report.md").exists()
    # the pool workers died with their parent (PR_SET_PDEATHSIG)
    pids = {store.load(k)["meta"]["pid"] for k in before}
    deadline = time.time() + 10
    while any(_alive(q) for q in pids) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_alive(q) for q in pids)

    r = subprocess.run(_cmd(out, "--workers", "2"), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    prov = json.loads((out / "provenance.json").read_text())
    after = set(store.keys())
    assert before <= after
    assert prov["store_runs_before"] == len(before)
    assert prov["runs_executed_now"] == len(after) - len(before)    # only the missing runs were run
    # each key once, and each record under the key of its inputs
    for k in after:
        assert run_key(store.load(k)["inputs"]) == k
    assert report_body((out / "report.md").read_text()) == report_body((ref / "report.md").read_text())
    assert (out / "campaign.json").read_text() == (ref / "campaign.json").read_text()
    # a third invocation runs nothing and writes the same report again
    r = subprocess.run(_cmd(out, "--workers", "1"), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "provenance.json").read_text())["runs_executed_now"] == 0
    assert report_body((out / "report.md").read_text()) == report_body((ref / "report.md").read_text())


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_ctrl_c_or_kill_stops_cleanly_and_keeps_the_finished_runs(tmp_path, sig):
    import signal
    signum = getattr(signal, sig)
    out = tmp_path / "int"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # a shell starts background jobs with SIGINT ignored, and Python keeps it ignored (no
    # KeyboardInterrupt): give the campaign the default disposition, as a terminal would
    p = subprocess.Popen(_cmd(out, "--workers", "2", "--synthetic-delay", "1.0"), cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    runs = out / "runs"
    t0 = time.time()
    while time.time() - t0 < 120 and not (runs.is_dir() and len(list(runs.glob("*.json"))) >= 4):
        assert p.poll() is None
        time.sleep(0.05)
    # 1 s a run: the signal lands long before the ~40 runs end, even on a loaded machine
    # (at 0.25 s a run the campaign once finished before a starved test sent it)
    assert p.poll() is None, "the campaign ended before it could be interrupted"
    p.send_signal(signum)  # Ctrl-C (the workers ignore it) or `kill PID`
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + signum, err
    assert "run the same command again to resume" in err
    store = RunStore(out)
    keys = store.keys()
    assert len(keys) >= 4
    pids = {store.load(k)["meta"]["pid"] for k in keys}
    deadline = time.time() + 10
    while any(_alive(q) for q in pids) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_alive(q) for q in pids)
