"""train.py --tensorboard: the learning curve as TensorBoard scalars, equal to metrics.csv, one line across a resume."""
import csv
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train as T  # noqa: E402
from gbtorch.checkpoint import load_checkpoint  # noqa: E402

pytest.importorskip("tensorboard")
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

ARGS = ["--trials", "3", "--movements", "6", "--eval-every", "2", "--quiet", "--no-plots"]


def scalars(logdir) -> dict:
    acc = EventAccumulator(str(logdir))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def metrics(out):
    with open(out / "metrics.csv") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def test_curve_equals_metrics_csv(tmp_path):
    out, tb = tmp_path / "run", tmp_path / "tb"
    assert T.main([*ARGS, "--out", str(out), "--tensorboard", str(tb)]) == 0
    s, rows = scalars(tb), metrics(out)
    for tag, col in (("dx/median", "dx_median"), ("dx/q10", "dx_q10"), ("dx/q90", "dx_q90"), ("dx/mean", "dx_mean"),
                     ("home/median", "home_median")):
        assert [st for st, _ in s[tag]] == [int(r["movement"]) for r in rows] == [0, 2, 4, 6]
        assert [v for _, v in s[tag]] == pytest.approx([r[col] for r in rows], rel=1e-6), tag
    count = load_checkpoint(out / "checkpoint.pt")["learner_state"]["count"]
    assert s["units/median"][-1] == (6, float(count.float().median()))
    assert [st for st, _ in s["speed/samples_per_s"]] == [2, 4, 6] and all(v > 0 for _, v in s["speed/samples_per_s"])


def test_resume_continues_one_curve(tmp_path):
    """A run that crashed after logging movement 4 is resumed from its periodic checkpoint at movement 2 (as
    after a hard kill): the TensorBoard curve equals the uninterrupted one, each step once (purge_step)."""
    import shutil

    full, tb_full = tmp_path / "full", tmp_path / "tb_full"
    assert T.main([*ARGS, "--out", str(full), "--tensorboard", str(tb_full)]) == 0
    cfg = T.config_from_args(T.parse_args(ARGS))
    part, tb = tmp_path / "part", tmp_path / "tb"

    def stop(loop):
        if loop.t == 2 * 25 + 1:  # the periodic checkpoint of movement 2 is on disk now
            shutil.copy(part / "checkpoint.pt", tmp_path / "ck2.pt")
        return loop.t >= 5 * 25 + 3

    assert T.train(cfg, part, quiet=True, plots=False, tensorboard=tb, checkpoint_every=2, stop=stop)["interrupted"]
    assert [st for st, _ in scalars(tb)["dx/median"]] == [0, 2, 4]
    T.train(cfg, part, quiet=True, plots=False, tensorboard=tb, resume=load_checkpoint(tmp_path / "ck2.pt"))
    got, want = scalars(tb), scalars(tb_full)
    for tag in ("dx/median", "dx/q25", "home/median", "units/median"):
        assert [st for st, _ in got[tag]] == [0, 2, 4, 6], tag
        assert got[tag] == want[tag], tag


def test_without_tensorboard_one_line(tmp_path):
    code = ("import sys; sys.modules['torch.utils.tensorboard'] = None; sys.path.insert(0, '.'); import train; "
            f"sys.exit(train.main({[*ARGS, '--out', str(tmp_path / 'o'), '--tensorboard', str(tmp_path / 'tb')]!r}))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and "pip install tensorboard" in err, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "tb").exists()
