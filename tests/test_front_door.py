"""The front door: `gbtorch train|eval|info` (and `python -m gbtorch`) give what train.py and gbtorch-eval give;
checkpoints written by main 5fd1412 evaluate to the rows that run wrote; a bug is a traceback, not exit 2."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fixture_compare import EVAL, FIX, RTOL, assert_rows_close, eval_row, last_row  # noqa: E402

import train as T  # noqa: E402
from gbtorch import cli  # noqa: E402
from gbtorch import eval as evaluation  # noqa: E402

RUN = ["robots/planar5.toml", "--trials", "2", "--movements", "6", "--eval-every", "3", "--seed", "2", "--quiet",
       "--no-plots"]


def _run(*argv):
    p = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_module_front_door_trains_and_evaluates_as_train_py(tmp_path):
    _run("train.py", *RUN, "--out", str(tmp_path / "old"))
    _run("-m", "gbtorch", "train", *RUN, "--out", str(tmp_path / "new"))
    assert (tmp_path / "new/metrics.csv").read_bytes() == (tmp_path / "old/metrics.csv").read_bytes()
    summary = json.loads((tmp_path / "new/summary.json").read_text())
    res = json.loads(_run("-m", "gbtorch", "eval", str(tmp_path / "new"), "--json"))
    assert res["dx"]["median"] == summary["dx_final_median"] and res["movements"] == 6
    assert all(f"  {c} " in _run("-m", "gbtorch", "--help") for c in ("train", "eval", "info"))


def test_cli_main_dispatches_to_the_commands(tmp_path, capsys):
    assert cli.main(["train", *RUN, "--out", str(tmp_path / "a")]) == 0
    assert T.main([*RUN, "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a/metrics.csv").read_text() == (tmp_path / "b/metrics.csv").read_text()
    capsys.readouterr()
    assert cli.main(["eval", str(tmp_path / "a"), "--json"]) == 0
    via_door = json.loads(capsys.readouterr().out)
    assert evaluation.main([str(tmp_path / "a"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == via_door
    assert cli.main(["info"]) == 0 and "shipped robots" in capsys.readouterr().out
    assert cli.main(["trian"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: unknown command 'trian'") and len(err.splitlines()) == 1


@pytest.mark.parametrize("ckpt", list(EVAL))
def test_main_5fd1412_checkpoint_evaluates_to_its_last_row(capsys, ckpt):
    """D^X median and q90, the home median and the movement count of eval = the checkpoint's last metrics row
    (written on another machine: within the measured tolerance, tests/fixture_compare.py)."""
    assert evaluation.main([str(FIX / ckpt), "--json"]) == 0
    got = [eval_row(json.loads(capsys.readouterr().out))]
    assert_rows_close(got, last_row(EVAL[ckpt], got[0]), RTOL["eval"], ckpt)


def test_a_bug_is_a_traceback_not_exit_2(tmp_path, monkeypatch, capsys):
    import gbtorch.eval
    import gbtorch.train

    def bug(*a, **k):
        raise ValueError("a bug inside gbtorch")

    assert T.main([*RUN, "--out", str(tmp_path)]) == 0
    monkeypatch.setattr(gbtorch.train, "measures", bug)
    with pytest.raises(ValueError, match="a bug inside gbtorch"):
        T.main([*RUN, "--out", str(tmp_path / "again")])
    monkeypatch.setattr(gbtorch.eval, "measures", bug)
    with pytest.raises(ValueError, match="a bug inside gbtorch"):
        cli.main(["eval", str(tmp_path)])
    capsys.readouterr()
    assert evaluation.main([str(tmp_path / "absent.pt")]) == 2            # the user's error stays one line
    assert capsys.readouterr().err.startswith("error: checkpoint not found")
