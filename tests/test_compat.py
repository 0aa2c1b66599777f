"""Behaviour pinned across redesigns: files written by main at 5fd1412 (tests/fixtures/main_5fd1412/).

Two short runs must write the metrics.csv of then, and checkpoints written by that main must load and resume
to the rows of an uninterrupted run made then. The files were written on another machine, so the numbers are
compared within tests/fixture_compare.RTOL, measured under every kernel set and MKL path
(benchmarks/fixture_spread.py), not by bytes; bitwise promises (resume, B-independence) are tested on one
machine elsewhere.
"""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fixture_compare import FIX, RESUME, RTOL, TRAIN, assert_rows_close, fixture, rows

ROOT = Path(__file__).resolve().parents[1]


def _train(*args, cwd=ROOT):
    p = subprocess.run([sys.executable, "train.py", *args, "--quiet", "--no-plots"], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return p


@pytest.mark.parametrize("ref", list(TRAIN))
def test_metrics_match_main_5fd1412(tmp_path, ref):
    _train(*TRAIN[ref], "--out", str(tmp_path))
    assert_rows_close(rows((tmp_path / "metrics.csv").read_text()), rows(fixture(ref).read_text()), RTOL[ref], ref)


@pytest.mark.parametrize("ref", list(RESUME))
def test_old_checkpoint_resumes_to_the_uninterrupted_rows(tmp_path, ref):
    ckpt, movements = RESUME[ref]
    shutil.copy(FIX / ckpt, tmp_path / "checkpoint.pt")
    _train("--resume", str(tmp_path / "checkpoint.pt"), "--movements", str(movements))
    # the resumed file also holds the row written where the old run ended; every uninterrupted row is there
    assert_rows_close(rows((tmp_path / "metrics.csv").read_text()), rows(fixture(ref).read_text()), RTOL[ref], ref,
                      whole=False)
