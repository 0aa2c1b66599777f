"""Checkpoints: contents, atomic writes, and exact resume (interrupted anywhere == uninterrupted)."""
import hashlib
import json
import signal
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train as T  # noqa: E402
from gbtorch.checkpoint import FORMAT_VERSION, CheckpointError, load_checkpoint, load_learner_state, restore  # noqa: E402

ARGS = ["--trials", "2", "--movements", "8", "--eval-every", "2", "--quiet"]


def cfg_of(*extra):
    return T.config_from_args(T.parse_args([*ARGS, *extra]))


def same(v, w) -> bool:
    if torch.is_tensor(v):
        return torch.is_tensor(w) and v.dtype == w.dtype and torch.equal(v, w)
    if isinstance(v, dict):
        return isinstance(w, dict) and v.keys() == w.keys() and all(same(v[k], w[k]) for k in v)
    return v == w


def same_outputs(a: Path, b: Path):
    assert (a / "metrics.csv").read_text() == (b / "metrics.csv").read_text()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for s in (sa, sb):
        s.pop("seconds")
        s.pop("interrupted")
    assert sa == sb
    ca, cb = load_checkpoint(a / "checkpoint.pt"), load_checkpoint(b / "checkpoint.pt")
    assert ca["learner_state"].keys() == cb["learner_state"].keys()
    for k, v in ca["learner_state"].items():
        assert torch.equal(v, cb["learner_state"][k]), k
    for k, v in ca["loop_state"].items():
        w = cb["loop_state"][k]
        assert same(v, w), k
    assert same(ca["plant_state"], cb["plant_state"])
    assert ca["samples"] == cb["samples"]


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    T.train(cfg_of(), out, quiet=True, plots=False)
    return out


def test_contents(full):
    ck = load_checkpoint(full / "checkpoint.pt")
    assert ck["format_version"] == FORMAT_VERSION and ck["gbtorch_version"]
    spec = ck["spec"]                                       # the resolved run: what restore builds from
    assert spec["learner"]["class"] == "gbtorch.learners.llm.LocallyLinearMap"
    assert spec["learner"]["args"]["trials"] == 2 and spec["learner"]["args"]["out_dim"] == 5
    assert spec["run"]["movements"] == 8 and spec["plant"]["ee"] == "tip" and spec["plant"]["type"] == "urdf"
    assert ck["config"]["run"]["movements"] == 8 and ck["config"]["plant"]["ee"] == "tip"
    text = spec["plant"]["urdf_text"]
    assert hashlib.sha256(text.encode()).hexdigest() == spec["plant"]["sha256"]
    assert ck["samples"] == 8 * 25 and ck["movements"] == 8
    assert ck["rng"]["kind"] == "counter" and ck["rng"]["t"] == 200 and set(ck["rng"]["global"]) >= {"torch", "python"}
    assert "home" in ck["plant_state"] and len(spec["goals"]["points"]) == 25 and len(spec["goals"]["points"][0]) == 2
    assert len(ck["history"]["rows"]) == 5 and ck["history"]["curve"].shape == (5, 2)
    assert not [p for p in full.iterdir() if p.suffix == ".tmp"]  # atomic: no temp files left


def test_failed_write_leaves_the_old_checkpoint(full, tmp_path, monkeypatch):
    """Atomicity: a save that dies after writing part of the file (disk full) leaves the previous checkpoint
    byte-for-byte unchanged and loadable, and no temp file behind."""
    import shutil

    from gbtorch import checkpoint as ckmod

    path = tmp_path / "checkpoint.pt"
    shutil.copy(full / "checkpoint.pt", path)
    old = path.read_bytes()
    r = restore(path)
    r.loop.run_samples(30)                                  # a newer state that would overwrite the file
    real_save = torch.save
    written = []

    def dies_halfway(obj, f, *a, **k):
        real_save(obj, f, *a, **k)
        size = Path(f).stat().st_size
        with open(f, "r+b") as fh:                          # only the first part reached the disk
            fh.truncate(size // 3)
        written.append((Path(f), size // 3))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ckmod.torch, "save", dies_halfway)
    with pytest.raises(OSError, match="No space left"):
        ckmod.save_checkpoint(path, r.loop, r.checkpoint["config"])
    monkeypatch.undo()
    (target, part), = written
    assert part > 1000 and target != path                    # a real part of the new file, in a temp file
    assert path.read_bytes() == old                          # the old checkpoint is untouched ...
    ck = load_checkpoint(path)                               # ... and loads
    assert ck["samples"] == 200
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]   # the partial temp file is gone
    # and the next successful save does replace it
    ckmod.save_checkpoint(path, r.loop, r.checkpoint["config"])
    assert load_checkpoint(path)["samples"] == 230


@pytest.mark.parametrize("stop_at", [137, 100])  # mid-movement, and exactly on a movement/eval boundary
def test_interrupt_anywhere_then_resume_is_bit_identical(full, tmp_path, stop_at):
    s = T.train(cfg_of(), tmp_path, quiet=True, plots=False, stop=lambda loop: loop.t >= stop_at)
    assert s["interrupted"] and s["samples"] == stop_at
    ck = load_checkpoint(tmp_path / "checkpoint.pt")
    T.train(ck["config"], tmp_path, quiet=True, plots=False, resume=ck)
    same_outputs(full, tmp_path)


def test_crash_then_resume_from_periodic_checkpoint(full, tmp_path):
    def crash(loop):
        if loop.t == 160:  # killed without any chance to save: the movement-4 checkpoint is what is left
            raise RuntimeError("power cut")
        return False

    with pytest.raises(RuntimeError):
        T.train(cfg_of(), tmp_path, quiet=True, plots=False, checkpoint_every=3, stop=crash)
    ck = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["movements"] == 6
    T.train(ck["config"], tmp_path, quiet=True, plots=False, resume=ck)
    same_outputs(full, tmp_path)


def test_resume_extends_with_movements(full, tmp_path):
    """--movements N on resume continues to N in total; equals a run made with N from the start."""
    T.main([*ARGS, "--movements", "4", "--out", str(tmp_path / "a"), "--no-plots"])
    assert T.main(["--resume", str(tmp_path / "a" / "checkpoint.pt"), "--movements", "8", "--quiet", "--no-plots"]) == 0
    full_cfg = json.loads((full / "summary.json").read_text())
    got = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert got["movements"] == 8 and got["dx_final_median"] == full_cfg["dx_final_median"]
    assert (tmp_path / "a" / "metrics.csv").read_text() == (full / "metrics.csv").read_text()


def test_sigterm_writes_checkpoint_and_resume_matches(full, tmp_path, monkeypatch, capsys):
    """A real SIGTERM, sent to this process as sample N = 137 begins (mid-movement 6): the run finishes that
    sample, writes every output with exactly N samples, main() returns 130; resuming gives the uninterrupted run."""
    import os

    from gbtorch.babbling.online import OnlineGoalBabbling

    N = 137
    reached_fallback = []

    def fallback(*a):                                   # if train's handler were missing, the signal lands here
        reached_fallback.append(a)                      # instead of killing pytest

    old_handler = signal.signal(signal.SIGTERM, fallback)
    real_sample = OnlineGoalBabbling.sample
    sent = []

    def sample(self):
        if self.t == N - 1 and not sent:
            sent.append(self.t)
            os.kill(os.getpid(), signal.SIGTERM)        # delivered now: Python runs the handler before returning
        real_sample(self)

    monkeypatch.setattr(OnlineGoalBabbling, "sample", sample)
    out = tmp_path / "run"
    try:
        rc = T.main([*ARGS, "--no-plots", "--checkpoint-every", "1", "--out", str(out)])
    finally:
        restored = signal.signal(signal.SIGTERM, old_handler)
    assert rc == 130 and sent == [N - 1] and not reached_fallback
    assert restored is fallback                             # train put the previous handler back
    assert "resume with" not in capsys.readouterr().err     # quiet
    ck = load_checkpoint(out / "checkpoint.pt")
    assert ck["samples"] == N and ck["movements"] == N // 25 and ck["rng"]["t"] == N
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and s["samples"] == N
    monkeypatch.setattr(OnlineGoalBabbling, "sample", real_sample)
    assert T.main(["--resume", str(out / "checkpoint.pt"), "--quiet", "--no-plots"]) == 0
    same_outputs(full, out)


def test_restore_rebuilds_from_file_alone(full, tmp_path):
    r = restore(full / "checkpoint.pt")
    assert r.loop.t == 200 and r.learner.trials == 2 and r.plant.action_dim == 5
    assert r.plant.source.endswith("planar_5.urdf")
    ck = load_checkpoint(full)  # a run directory works too
    assert ck["path"].endswith("checkpoint.pt")


def test_load_learner_state_shape_mismatch(full):
    from gbtorch.learners.llm import LocallyLinearMap

    ck = load_checkpoint(full / "checkpoint.pt")
    wrong = LocallyLinearMap(2, 2, 3, torch.zeros(3), torch.zeros(2))
    with pytest.raises(CheckpointError, match="out_dim=5"):
        load_learner_state(wrong, ck)


def _variant(name):
    if name.startswith("bha"):  # Algorithm 3 on a hull plant with its own buffers; bha-psi: + wrapper learner
        cfg = T.config_from_args(T.parse_args([str(ROOT / "robots" / "bha.toml"), "--trials", "1", "--movements", "2",
                                               "--eval-every", "1", "--quiet"]))
        cfg["goals"]["check"] = "off"
        if name == "bha":
            cfg["babbling"].pop("coords", None)
        return cfg, 50
    cfg = cfg_of("--movements", "3")  # the closed-form planar arm, float64
    cfg["plant"] = {"type": "planar", "dof": 3}
    cfg["run"]["dtype"] = "float64"
    return cfg, 37


@pytest.mark.parametrize("name", ["bha", "bha-psi", "planar"])
def test_resume_other_plants_and_learners(tmp_path, name):
    cfg, stop_at = _variant(name)
    T.train(cfg, tmp_path / "full", quiet=True, plots=False)
    T.train(cfg, tmp_path / "cut", quiet=True, plots=False, stop=lambda loop: loop.t >= stop_at)
    ck = load_checkpoint(tmp_path / "cut" / "checkpoint.pt")
    assert ck["samples"] == stop_at
    T.train(ck["config"], tmp_path / "cut", quiet=True, plots=False, resume=ck)
    same_outputs(tmp_path / "full", tmp_path / "cut")


@pytest.mark.parametrize("kind", ["polynomial", "mlp", "mlp-averaged", "annealed-llm"])
def test_rebuild_is_generic_over_learner_class(tmp_path, kind):
    """Any learner with config() == its constructor arguments comes back from class + config + state_dict."""
    from gbtorch.babbling.online import OnlineGoalBabbling
    from gbtorch.checkpoint import save_checkpoint
    from gbtorch.plants.planar import PlanarArm

    plant = PlanarArm(3)
    if kind == "polynomial":
        from gbtorch.learners.polynomial import Polynomial as L

        learner = L(2, 2, 3, degree=2, home=plant.home)
    elif kind == "mlp":
        from gbtorch.learners.mlp import MLP as L

        learner = L(2, 2, 3, hidden=(8,), home=plant.home, seed=3)
    elif kind == "mlp-averaged":   # issue 29: the averages and the schedule's position are state too
        from gbtorch.learners.mlp import MLP as L

        learner = L(2, 2, 3, hidden=(8,), home=plant.home, seed=3, kernel="manual", average=0.99, batch=16,
                    late_batch=4, late_after=25)
    else:   # the LLM's per-unit experience (resp) is state too, and grows with the units
        from gbtorch.learners.llm import LocallyLinearMap as L

        learner = L(2, 2, 3, plant.home, plant.home_outcome(), capacity=2, rule="annealed")
    goals = torch.tensor([[0.4, 0.1], [0.6, -0.2]])
    loop = OnlineGoalBabbling(plant, learner, goals, seed=2)
    loop.run_samples(30)
    cfg = {"name": "t", "plant": {"type": "planar", "dof": 3}, "goals": {"points": goals.tolist()},
           "learner": {"type": kind}, "run": {"trials": 2}}
    save_checkpoint(tmp_path / "c.pt", loop, cfg)
    r = restore(tmp_path / "c.pt")
    assert type(r.learner) is L and r.loop.t == 30
    x = torch.rand(2, 5, 2)
    assert torch.equal(r.learner(x), learner(x))
    loop.run_samples(20)
    r.loop.run_samples(20)
    sa, sb = learner.state_dict(), r.learner.state_dict()
    assert list(sa) == list(sb)
    for k in sa:
        if torch.is_tensor(sa[k]):
            assert torch.equal(sa[k], sb[k]), k
        else:  # the MLP's Adam moments (extra state) continue exactly too
            moments = [(a, b) for i in sa[k]["adam"]["state"] for a, b in zip(sa[k]["adam"]["state"][i].values(),
                                                                              sb[k]["adam"]["state"][i].values())]
            assert moments and all(torch.equal(a, b) for a, b in moments), k
