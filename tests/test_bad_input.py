"""The bad-input table (README "Bad input"): every row is a one-line error naming the problem (exit 2,
no traceback) or a documented safe behaviour. One test per row."""
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train as T  # noqa: E402
from gbtorch import eval as evaluation  # noqa: E402
from gbtorch.babbling.online import OnlineGoalBabbling  # noqa: E402
from gbtorch.checkpoint import CheckpointError, load_checkpoint, load_learner_state, restore  # noqa: E402
from gbtorch.learners.llm import LocallyLinearMap  # noqa: E402
from gbtorch.plants.planar import PlanarArm  # noqa: E402

URDF5 = ROOT / "urdf" / "planar_5.urdf"
TINY = ["--trials", "1", "--movements", "1", "--quiet", "--no-plots"]
GRID = ["--goals", "0.1:0.7:3,-0.3:0.3:3"]


def fails(capsys, main, argv, *words):
    """main(argv) exits 2 with one 'error: ...' line on stderr containing every word, and no traceback."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    return err


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    out = tmp_path_factory.mktemp("ck")
    assert T.main(["--trials", "2", "--movements", "1", "--quiet", "--no-plots", "--out", str(out)]) == 0
    return out / "checkpoint.pt"


# -- robot description ------------------------------------------------------------------------------
def test_missing_urdf(capsys, tmp_path):
    fails(capsys, T.main, [tmp_path / "nope.urdf", "--ee", "tip", *GRID, *TINY, "--out", tmp_path], "URDF file not found")


def test_corrupt_urdf(capsys, tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="x"><link name="a"/><joint')
    fails(capsys, T.main, [bad, "--ee", "tip", *GRID, *TINY, "--out", tmp_path], "malformed URDF")


def test_empty_urdf(capsys, tmp_path):
    empty = tmp_path / "empty.urdf"
    empty.write_text("  \n")
    fails(capsys, T.main, [empty, "--ee", "tip", *GRID, *TINY, "--out", tmp_path], "URDF file is empty")


def test_unknown_end_effector_link(capsys, tmp_path):
    fails(capsys, T.main, [URDF5, "--ee", "hand", *GRID, *TINY, "--out", tmp_path],
          "unknown end-effector link 'hand'", "links are: base")


def test_unknown_joint(capsys, tmp_path):
    fails(capsys, T.main, [URDF5, "--ee", "tip", "--joints", "j1,jX", *GRID, *TINY, "--out", tmp_path],
          "unknown joint 'jX'", "actuated joints: j1")


# -- presets and goals ------------------------------------------------------------------------------
def test_preset_unknown_key(capsys, tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('name = "p"\n[babbling]\nlearning_rate = 0.1\n')
    fails(capsys, T.main, [p, *TINY, "--out", tmp_path], "unknown key babbling.'learning_rate'", "lr")


def test_preset_wrong_type(capsys, tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('[run]\ntrials = "ten"\n')
    fails(capsys, T.main, [p, *TINY, "--out", tmp_path], "run.trials must be int", "'ten'")


def test_goals_wrong_dimension(capsys, tmp_path, ckpt):
    fails(capsys, T.main, ["--goals", "0.1:0.7:5", *TINY, "--out", tmp_path], "goals have dimension", "observes 2")
    fails(capsys, evaluation.main, [ckpt, "--goals", "0.1:0.7:3,0:1:2,0:1:2"], "3 coordinates per goal", "observes 2")


# -- plant observations -----------------------------------------------------------------------------
class FlakySensor(PlanarArm):
    """Every 7th step returns NaN (trial 0) or inf (trial 1) for the observed outcome."""

    def __init__(self):
        super().__init__(3, dtype=torch.float64)
        self.calls = 0

    def step(self, q_cmd):
        q, x = super().step(q_cmd)
        self.calls += 1
        if self.calls % 7 == 0:
            x = x.clone()
            x[self.calls % 2] = float("nan") if self.calls % 2 == 0 else float("inf")
        return q, x


class Spy(LocallyLinearMap):
    seen = []

    def update(self, x, q, w, lr):
        Spy.seen.append((x.clone(), q.clone(), w.clone()))
        super().update(x, q, w, lr)


def test_nonfinite_observation_is_skipped_counted_and_never_learned(tmp_path):
    plant = FlakySensor()
    learner = Spy(2, 2, 3, plant.home, plant.home_outcome(), dtype=torch.float64)
    goals = torch.tensor([[0.3, 0.2], [0.5, -0.1]], dtype=torch.float64)
    loop = OnlineGoalBabbling(plant, learner, goals, seed=1)
    Spy.seen.clear()
    loop.run_movements(4)
    assert loop.skipped == 100 // 7                                # one trial per bad step, counted
    assert all(torch.isfinite(x).all() and torch.isfinite(q).all() for x, q, _ in Spy.seen)  # never seen
    bad = [i for i in range(100) if (i + 1) % 7 == 0]
    for i in bad:
        assert Spy.seen[i][2][(i + 1) % 2] == 0                    # weight 0 for the bad trial
    assert all(torch.isfinite(p).all() for p in learner.state_dict().values() if p.is_floating_point())


# -- checkpoints ------------------------------------------------------------------------------------
def test_checkpoint_for_another_robot(capsys, ckpt, tmp_path):
    fails(capsys, T.main, [ROOT / "robots" / "planar20.toml", "--resume", ckpt, "--quiet", "--out", tmp_path],
          "checkpoint is for URDF planar_5.urdf", "not URDF planar_20.urdf")
    with pytest.raises(CheckpointError, match="checkpoint is for"):
        restore(ckpt, plant=PlanarArm(5))


def test_checkpoint_for_another_learner_shape(ckpt):
    ck = load_checkpoint(ckpt)
    with pytest.raises(CheckpointError, match="trials=2, this learner 3"):
        load_learner_state(LocallyLinearMap(3, 2, 5, torch.zeros(5), torch.zeros(2)), ck)
    with pytest.raises(CheckpointError, match="out_dim=5, this learner 4"):
        load_learner_state(LocallyLinearMap(2, 2, 4, torch.zeros(4), torch.zeros(2)), ck)
    ck["learner_state"] = {**ck["learner_state"], "o": ck["learner_state"]["o"][..., :3]}
    with pytest.raises(CheckpointError, match="does not fit this learner"):
        load_learner_state(LocallyLinearMap(2, 2, 5, torch.zeros(5), torch.zeros(2)), ck)


def test_truncated_checkpoint(capsys, ckpt, tmp_path):
    cut = tmp_path / "cut.pt"
    data = ckpt.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    fails(capsys, evaluation.main, [cut], "truncated or corrupt")
    fails(capsys, T.main, ["--resume", cut, "--quiet"], "truncated or corrupt")
    (tmp_path / "zero.pt").write_bytes(b"")
    fails(capsys, evaluation.main, [tmp_path / "zero.pt"], "checkpoint file is empty")
    fails(capsys, evaluation.main, [tmp_path / "absent.pt"], "checkpoint not found")


def test_checkpoint_from_newer_format(capsys, ckpt, tmp_path):
    state = torch.load(ckpt, weights_only=True)
    state["format_version"] = 99
    newer = tmp_path / "newer.pt"
    torch.save(state, newer)
    fails(capsys, evaluation.main, [newer], "format version 99", "upgrade gbtorch")


def test_resume_cannot_change_the_experiment(capsys, ckpt):
    fails(capsys, T.main, ["--resume", ckpt, "--trials", "5", "--quiet"], "--trials cannot change when resuming")


# -- environment ------------------------------------------------------------------------------------
@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_device_cuda_without_cuda(capsys, ckpt, tmp_path):
    fails(capsys, T.main, ["--device", "cuda", *TINY, "--out", tmp_path], "CUDA is not available", "--device cpu")
    fails(capsys, evaluation.main, [ckpt, "--device", "cuda"], "CUDA is not available")


def test_output_directory_not_writable(capsys, tmp_path, ckpt):
    blocker = tmp_path / "file"
    blocker.write_text("")
    fails(capsys, T.main, [*TINY, "--out", blocker / "run"], "output directory", "is not writable")
    fails(capsys, evaluation.main, [ckpt, "--plot", blocker / "figs"], "plot directory", "is not writable")
    import os

    if os.geteuid() != 0:  # root writes anywhere; the read-only case is only testable as a user
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        fails(capsys, T.main, [*TINY, "--out", ro], "is not writable")


# -- issue 14: validation at the door ---------------------------------------------------------------
def _chain(tmp_path, axis="0 0 1", origin="0.25 0 0", lower="-2", upper="2"):
    """A 3-joint planar chain with one joint (j1) spoiled as asked."""
    s = '<robot name="t"><link name="base"/><link name="l0"/><link name="l1"/><link name="l2"/><link name="tip"/>'
    prev = "base"
    for i in range(3):
        ax, org, lo, hi = (axis, origin, lower, upper) if i == 1 else ("0 0 1", "0.25 0 0", "-2", "2")
        s += (f'<joint name="j{i}" type="revolute"><parent link="{prev}"/><child link="l{i}"/><origin xyz="{org}"/>'
              f'<axis xyz="{ax}"/><limit lower="{lo}" upper="{hi}" effort="1" velocity="1"/></joint>')
        prev = f"l{i}"
    s += f'<joint name="jt" type="fixed"><parent link="{prev}"/><child link="tip"/><origin xyz="0.25 0 0"/></joint></robot>'
    p = tmp_path / "chain.urdf"
    p.write_text(s)
    return [p, "--ee", "tip", "--coords", "xy", *TINY, "--out", tmp_path / "run"]


def test_urdf_axis_of_zero_length(capsys, tmp_path):
    fails(capsys, T.main, _chain(tmp_path, axis="0 0 0"), "joint 'j1'", 'axis xyz="0 0 0"> has zero length')


def test_urdf_non_finite_origin(capsys, tmp_path):
    fails(capsys, T.main, _chain(tmp_path, origin="nan 0 0"), "joint 'j1'", "<origin> has NaN or inf")


def test_urdf_non_finite_limit(capsys, tmp_path):
    fails(capsys, T.main, _chain(tmp_path, upper="inf"), "joint 'j1'", "<limit upper> is inf")
    fails(capsys, T.main, _chain(tmp_path, lower="nan"), "joint 'j1'", "<limit lower> is nan")


def test_urdf_lower_above_upper(capsys, tmp_path):
    fails(capsys, T.main, _chain(tmp_path, lower="1.5", upper="-1"), "joint 'j1'", "lower 1.5 > upper -1")


@pytest.mark.parametrize("flag,value,words", [
    ("--trials", "0", "--trials must be a whole number >= 1"),
    ("--trials", "-3", "--trials must be a whole number >= 1"),
    ("--movements", "-5", "--movements must be a whole number >= 1"),
    ("--eval-every", "0", "--eval-every must be a whole number >= 1"),
    ("--checkpoint-every", "0", "--checkpoint-every must be a whole number >= 1"),
    ("--seed", "-1", "--seed must be a whole number >= 0"),
    ("--lr", "nan", "--lr must be a finite number > 0"),
    ("--lr", "inf", "--lr must be a finite number > 0"),
    ("--lr", "-0.1", "--lr must be a finite number > 0"),
])
def test_numeric_flag_out_of_range(capsys, tmp_path, flag, value, words):
    argv = ["--trials", "1", "--movements", "1", "--quiet", "--no-plots", "--out", tmp_path]
    fails(capsys, T.main, [*argv, flag, value], words, value)
    assert not (tmp_path / "metrics.csv").exists()                       # rejected before any work


def test_preset_values_out_of_range(capsys, tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('[run]\ntrials = 0\n')
    fails(capsys, T.main, [p, "--quiet", "--out", tmp_path], "run.trials must be >= 1, got 0")
    p.write_text('[babbling]\nlr = nan\n')
    fails(capsys, T.main, [p, "--quiet", "--out", tmp_path], "babbling.lr must be a finite number")
    from gbtorch import config as C

    with pytest.raises(C.ConfigError, match="babbling.sigma must be a finite number"):   # configs built in code
        C.build_params({"sigma": float("inf")})
    p.write_text('[plant]\ntype = "planar"\ndof = 3\nhome = "bent"\n')
    fails(capsys, T.main, [p, "--quiet", "--out", tmp_path], "plant.home must be", "auto, mid, zero", "'bent'")
    p.write_text('[plant]\ntype = "planar"\ndof = 3\n[goals]\nauto = false\n')
    fails(capsys, T.main, [p, "--quiet", "--out", tmp_path], "goals.auto must be true", "False")


def test_negative_goal_values_without_equals(capsys, tmp_path):
    args = T.parse_args([str(URDF5), "--ee", "tip", "--goals", "-0.3:0.3:3,0.1:0.7:3", "--home", "-1,.5,.5,.5,.5"])
    assert args.goals == "-0.3:0.3:3,0.1:0.7:3" and args.home == "-1,.5,.5,.5,.5"
    assert T.main([URDF5, "--ee", "tip", "--coords", "xy", "--goals", "-0.3:0.3:3,0.1:0.7:3", *TINY,
                   "--out", tmp_path]) == 0
    cfg = T.config_from_args(T.parse_args([str(URDF5), "--ee", "tip", "--goals", "-0.3:0.3:3,-0.7:-0.1:3"]))
    assert cfg["goals"]["points"][0] == [-0.3, -0.7]


def test_bad_home_flag(capsys, tmp_path):
    base = [URDF5, "--ee", "tip", "--coords", "xy", *GRID, *TINY, "--out", tmp_path]
    fails(capsys, T.main, [*base, "--home", "bent"], "--home 'bent'", "auto, mid, zero")
    fails(capsys, T.main, [*base, "--home", "0,nan,0,0,0"], "--home", "finite")
    fails(capsys, T.main, [*base, "--home", "0,0"], "home posture has 2 values", "5 action joints")


def test_bad_auto_goals_size(capsys, tmp_path):
    for spec in ("auto:0", "auto:-1", "auto:big", "auto:nan"):
        fails(capsys, T.main, [URDF5, "--ee", "tip", "--coords", "xy", "--goals", spec, *TINY, "--out", tmp_path],
              "auto:SIZE needs a box edge SIZE > 0")


def test_goals_file_messages(capsys, tmp_path):
    run = [URDF5, "--ee", "tip", "--coords", "xy", *TINY, "--out", tmp_path]
    fails(capsys, T.main, [*run, "--goals", tmp_path / "absent.csv"], "goals file not found", "absent.csv")
    fails(capsys, T.main, [*run, "--goals", "nofile"], "goals file not found: nofile")
    (tmp_path / "empty.csv").write_text("# nothing here\n\n")
    fails(capsys, T.main, [*run, "--goals", tmp_path / "empty.csv"], "empty.csv is empty", "one goal per row")
    (tmp_path / "ragged.csv").write_text("0.3,0.1\n0.4,0.2,0.0\n")
    fails(capsys, T.main, [*run, "--goals", tmp_path / "ragged.csv"], "line 2 has 3 values, the first goal has 2")
    (tmp_path / "words.csv").write_text("0.3,0.1\nx,y\n")
    fails(capsys, T.main, [*run, "--goals", tmp_path / "words.csv"], "line 2 is not numbers")
    import numpy as np

    np.save(tmp_path / "flat.npy", np.zeros(4))
    fails(capsys, T.main, [*run, "--goals", tmp_path / "flat.npy"], "expected a (K, n) table", "shape (4,)")
    (tmp_path / "wide.csv").write_text("0.3,0.1,0.0\n")
    fails(capsys, T.main, [*run, "--goals", tmp_path / "wide.csv"], "goals have dimension (3,)", "observes 2")


def test_bare_urdf_without_ee(capsys, tmp_path):
    fails(capsys, T.main, [URDF5, *TINY, "--out", tmp_path], "needs --ee LINK", "--info")


def test_quiet_hides_progress_but_not_the_summary(capsys, tmp_path):
    import json

    assert T.main(["--trials", "1", "--movements", "2", "--quiet", "--no-plots", "--out", tmp_path]) == 0
    cap = capsys.readouterr()
    assert cap.err == ""
    assert json.loads(cap.out)["movements"] == 2
    assert T.main(["--trials", "1", "--movements", "20", "--eval-every", "10", "--no-plots", "--out", tmp_path]) == 0
    cap = capsys.readouterr()
    assert "20/20" in cap.err and "mov/s" in cap.err and "median D^X" in cap.err      # tqdm: count, rate, D^X
    assert json.loads(cap.out)["movements"] == 20


def test_bad_learner_radius(capsys, tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('[plant]\ntype = "planar"\ndof = 3\n[goals]\nauto = true\n[learner]\nradius = "big"\n')
    fails(capsys, T.main, [p, "--quiet", "--out", tmp_path], "learner.radius must be a number > 0 or 'auto'", "'big'")


def test_home_on_a_limit_warns_in_one_line_and_runs(capsys, tmp_path):
    argv = _chain(tmp_path, lower="0", upper="2")
    assert T.main([*argv, "--home", "0.5,0,0.5", "--goals", "auto:0.05"]) == 0          # j1 on its lower limit
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["warning: home posture on or within 2% of a joint limit: j1=0 in [0, 2]; babbling cannot "
                   "explore past a limit (try --home auto or [plant] home = \"auto\")"]
    assert T.main([*argv, "--goals", "auto:0.05"]) == 0                      # auto home: no warning
    assert capsys.readouterr().err == ""


def test_eval_goals_auto_and_negative_values(capsys, ckpt):
    import json

    assert evaluation.main([str(ckpt), "--goals", "-0.3:0.3:3,0.1:0.7:3", "--json"]) == 0       # no '=' needed
    assert json.loads(capsys.readouterr().out)["goals"]["count"] == 9
    assert evaluation.main([str(ckpt), "--goals", "auto:0.1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["goals"]["count"] == 25                   # 5 x 5 around home


@pytest.mark.parametrize("argv, words", [(["--learner", "poly"], ["--compile", "LocallyLinearMap", "Polynomial"]),
                                         ([str(ROOT / "robots" / "bha.toml")], ["--compile", "Algorithm 2"])])
def test_compile_of_a_loop_it_does_not_cover(capsys, tmp_path, argv, words):
    """--compile covers Algorithm 2 with the LLM; anything else is a one-line error before any compiling."""
    fails(capsys, T.main, [*argv, "--compile", *TINY, "--out", tmp_path], *words)
