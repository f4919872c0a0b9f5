"""The command line as scripts see it (design §9.2, §9.3, §9.7): documented exit codes, one
line per user mistake and no traceback, SIGTERM/SIGHUP during a real-time test handled like
Ctrl-C (safe stop, file written). Every command runs in a subprocess, as a user runs it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import session_cache
from rtdst import exitcodes
from rtdst.config import paper_template
from rtdst.results import attr_flag, open_result


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return {**os.environ, "RTDST_CACHE_DIR": str(session_cache()), "COLUMNS": "200"}


@pytest.fixture
def small(tmp_path: Path) -> Path:
    """The paper's system in 2-D on a 2 m mesh (seconds to build)."""
    path = tmp_path / "small.toml"
    path.write_text(paper_template().replace("dimension = 3 ", "dimension = 2 ")
                    .replace("element_size = 1.0 ", "element_size = 2.0 "))
    return path


def _rtdst(env: dict[str, str], *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rtdst", *args], capture_output=True,
                          text=True, env=env, timeout=timeout)


def _one_clean_line(result: subprocess.CompletedProcess, code: int, text: str) -> None:
    assert result.returncode == code, (result.stdout, result.stderr)
    assert text in result.stderr, result.stderr
    assert "Traceback" not in result.stderr + result.stdout


def test_help_lists_the_exit_codes(env):
    out = _rtdst(env, "--help")
    assert out.returncode == 0
    text = " ".join(out.stdout.split())
    for code, meaning in exitcodes.EXIT_CODES.items():
        assert f"{code} {' '.join(meaning.split()[:2])}" in text


def test_user_mistakes_are_one_line_with_their_code(env, small, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(paper_template().replace("density = 1730.0", "density = inf", 1))
    _one_clean_line(_rtdst(env, "simulate", str(bad)), exitcodes.BAD_INPUT,
                    "soil.layers[0].density")
    _one_clean_line(_rtdst(env, "test", str(small), "--set", "test.lab='replay'"),
                    exitcodes.LAB_FAILURE, "needs test.replay_file")


def _invoke(*args: str):
    """The same commands in this process (the exit codes are the command's own)."""
    from typer.testing import CliRunner

    from rtdst.cli import app

    return CliRunner().invoke(app, list(args))


def test_output_paths_and_numbers_are_checked_before_anything_runs(small, tmp_path):
    def refused(result, text: str) -> None:
        assert result.exit_code == exitcodes.BAD_INPUT, result.output
        assert text in result.output and "Traceback" not in result.output

    refused(_invoke("simulate", str(small), "--out", str(tmp_path / "no" / "a.nc")),
            "does not exist")
    before = small.read_text()  # the input is never overwritten, not even with --force
    refused(_invoke("simulate", str(small), "--out", str(small), "--force"),
            "is an input of this command")
    assert small.read_text() == before
    refused(_invoke("simulate", str(small), "--set", "analysis.rate_hz=nan"),
            "analysis.rate_hz")
    refused(_invoke("simulate", str(small), "--pga", "inf"), "ground_motion.pga_g")
    refused(_invoke("simulate", str(small), "--dt", "1/0"), "--dt")
    refused(_invoke("compare", str(small), str(small)), "not a NetCDF file")
    refused(_invoke("report", str(tmp_path / "nowhere")), "is not a folder of runs")


def test_debug_shows_the_traceback(env, small):
    out = _rtdst(env, "--debug", "test", str(small), "--set", "test.lab='replay'")
    assert out.returncode == exitcodes.LAB_FAILURE
    assert "Traceback" in out.stderr and "needs test.replay_file" in out.stderr


def test_an_unreachable_scheduler_is_a_connection_failure(tmp_path, monkeypatch):
    import rtdst.campaign.runner as runner

    monkeypatch.setattr(runner, "SCHEDULER_TIMEOUT", "1s")
    spec = tmp_path / "cases.toml"
    spec.write_text('[[cases]]\nrecord = "elcentro"\npga_g = 0.1\ntest = false\n'
                    '[defaults]\n"soil.kind" = "rigid"\n')
    result = _invoke("campaign", str(spec), "--out", str(tmp_path / "runs"), "--scheduler",
                     "tcp://127.0.0.1:9")
    assert result.exit_code == exitcodes.LAB_FAILURE, result.output
    assert "cannot reach the dask scheduler" in result.output


def test_a_complete_test_exits_0_and_a_stopped_one_3(env, small, tmp_path):
    common = ["test", str(small), "--no-realtime", "--lab", "ideal", "--duration", "1"]
    ok = tmp_path / "ok.nc"
    done = _rtdst(env, *common, "--out", str(ok))
    assert done.returncode == exitcodes.COMPLETE, done.stderr
    assert attr_flag(open_result(ok), "completed")
    # an output that exists is refused unless --force
    _one_clean_line(_rtdst(env, *common, "--out", str(ok)), exitcodes.BAD_INPUT,
                    "exists; pass --force")
    stopped = tmp_path / "stopped.nc"
    out = _rtdst(env, *common, "--set", "test.limits.displacement=0.002", "--out",
                 str(stopped))
    assert out.returncode == exitcodes.STOPPED, out.stderr
    ds = open_result(stopped)
    assert ds.attrs["completed"] == 0 and not attr_flag(ds, "completed")
    assert ds.attrs["stop_cause"] == "limit" and "displacement limit" in ds.attrs[
        "stopped_because"]
    assert abs(ds["stop_displacement"].values).max() <= 0.002
    assert ds["stop_command"].values[-1] == 0.0


# The child runs `rtdst test` in real time and says when its loop is at step 300.
_CHILD = textwrap.dedent("""
    import sys
    from rtdst.realtime import partitioned
    step = partitioned.PartitionedTest.step
    def announced(self, k):
        if k == 300:
            print("LOOP", flush=True)
        step(self, k)
    partitioned.PartitionedTest.step = announced
    from rtdst.cli import app
    app(sys.argv[1:], prog_name="rtdst")
""")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_during_a_real_time_test_stop_it_safely(env, small, tmp_path,
                                                                    signum):
    out = tmp_path / "test.nc"
    args = ["test", str(small), "--lab", "ideal", "--rate", "512", "--duration", "3",
            "--set", "test.max_overruns=1000000", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    for line in proc.stdout:
        if line.startswith("LOOP"):
            break
    proc.send_signal(signum)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == exitcodes.STOPPED, stderr
    ds = open_result(out)
    name = signal.Signals(signum).name
    assert ds.attrs["stop_cause"] == "signal"
    assert f"stopped by {name}" in ds.attrs["stopped_because"]
    assert 300 <= ds.sizes["time"] < 3 * 512  # the signal came during step 300 or later
    assert ds.sizes["stop_time"] > 0 and ds["stop_command"].values[-1] == 0.0
    assert "Traceback" not in stderr


def test_a_site_whose_table_acceleration_reads_constant_keeps_its_files(env, small, tmp_path):
    """A replayed site whose table accelerometer reads a constant: the delay estimate cannot
    be computed ("a signal is constant"); the test's file and summary are written, the delay
    recorded as unavailable with that reason, and the exit code is the test's own (0)."""
    import json

    import numpy as np

    from rtdst.results import save

    first = tmp_path / "ideal.nc"
    done = _rtdst(env, "test", str(small), "--no-realtime", "--lab", "ideal", "--duration",
                  "0.5", "--out", str(first))
    assert done.returncode == 0, done.stderr
    ds = open_result(first).load()
    ds["table_achieved"][:] = 0.25  # a stuck accelerometer
    stuck = save(ds, tmp_path / "stuck.nc")
    out, summary = tmp_path / "replayed.nc", tmp_path / "replayed.json"
    run = _rtdst(env, "test", str(small), "--no-realtime", "--duration", "0.5", "--set",
                 "test.lab='replay'", "--set", f"test.replay_file='{stuck}'", "--out", str(out),
                 "--summary", str(summary))
    assert run.returncode == exitcodes.COMPLETE, (run.stdout, run.stderr)
    back = open_result(out)
    assert attr_flag(back, "completed") and np.isnan(back.attrs["delay_xcorr_ms"])
    why = json.loads(summary.read_text())["unavailable"]["delay_xcorr_ms"]
    assert "a signal is constant: no delay can be estimated" in why
    assert "delay by cross-correlation of command and table: unavailable" in " ".join(
        run.stdout.split())
