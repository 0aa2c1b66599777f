"""One construction path: a run built from a preset, from CLI flags and from a checkpoint (or its spec alone)
is the same run: same plant forward kinematics, same goals, same learner outputs, same spec."""
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train as T  # noqa: E402
from gbtorch import config as C  # noqa: E402
from gbtorch.babbling.goals import chain_reach  # noqa: E402
from gbtorch.checkpoint import CheckpointError, restore, save_checkpoint  # noqa: E402
from gbtorch.evaluate import measures  # noqa: E402
from gbtorch.plants.base import Plant  # noqa: E402
from gbtorch.spec.build import build  # noqa: E402
from gbtorch.spec.plants import PLANTS, PlantType  # noqa: E402

URDF5 = ROOT / "urdf" / "planar_5.urdf"
HOME = [-1.0, 0.6, 0.5, 0.4, 0.3]
PRESET = f"""name = "p5"
[plant]
urdf = "{URDF5}"
ee = "tip"
coords = "xy"
home = {HOME}
[goals]
x = [0.3, 0.4, 0.5]
y = [-0.2, 0.0, 0.2]
[learner]
type = "llm"
radius = "auto"
[run]
trials = 3
seed = 5
"""
FLAGS = [str(URDF5), "--ee", "tip", "--coords", "xy", "--home", ",".join(map(str, HOME)),
         "--goals", "0.3:0.5:3,-0.2:0.2:3", "--trials", "3", "--seed", "5"]


def same_run(a, b, x_probe):
    q = torch.rand(7, a.plant.action_dim, generator=torch.Generator().manual_seed(0)) * 2 - 1
    assert torch.equal(a.plant(q), b.plant(q)) and torch.equal(a.plant.execute(3 * q), b.plant.execute(3 * q))
    assert torch.equal(a.goals, b.goals)
    assert type(a.learner) is type(b.learner) and torch.equal(a.learner(x_probe), b.learner(x_probe))
    assert a.loop.t == b.loop.t and torch.equal(a.loop.x_end, b.loop.x_end)


@pytest.fixture()
def runs(tmp_path):
    (tmp_path / "p.toml").write_text(PRESET)
    return build(C.load_preset(tmp_path / "p.toml")), build(T.config_from_args(T.parse_args(FLAGS)))


def test_preset_flags_checkpoint_and_spec_build_the_same_run(runs, tmp_path):
    preset, flags = runs
    x = torch.rand(3, 4, 2, generator=torch.Generator().manual_seed(1))
    same_run(preset, flags, x)
    assert preset.spec["learner"] == flags.spec["learner"]                # radius "auto" resolved alike
    assert preset.spec["learner"]["args"]["radius"] == 0.1 * chain_reach(preset.plant)   # AUTO_RADIUS x reach
    fresh = build(preset.spec)                                            # from its plain-data spec alone
    same_run(preset, fresh, x)
    assert fresh.spec == preset.spec                                      # the spec is a fixpoint of build
    preset.loop.run_samples(60)
    save_checkpoint(tmp_path / "c.pt", preset.loop, preset.config)
    back = restore(tmp_path / "c.pt")
    same_run(preset, back, x)
    assert back.spec == preset.spec
    preset.loop.run_samples(40)
    back.loop.run_samples(40)
    same_run(preset, back, x)


def test_psi_coords_belong_to_the_loop_and_old_presets_still_say_learner(tmp_path):
    """bha.toml says [babbling] coords = "psi"; a preset that still says [learner] coords builds the same run."""
    text = (ROOT / "robots" / "bha.toml").read_text()
    assert 'coords = "psi"' in text.split("[babbling]")[1]
    old = text.replace('coords = "psi"', "", 1).replace("[learner]\n", '[learner]\ncoords = "psi"\n', 1)
    (tmp_path / "old.toml").write_text(old)
    cfg = {"run": {"trials": 2}, "goals": {"points": [[0.1, 0.0, 0.6], [0.0, 0.1, 0.62]]}}
    new = build({**C.load_preset(ROOT / "robots" / "bha.toml"), **cfg})
    was = build({**C.load_preset(tmp_path / "old.toml"), **cfg})
    x = torch.tensor([[[0.05, 0.0, 0.6]], [[0.0, 0.05, 0.61]]])
    same_run(new, was, x)
    assert type(new.learner).__name__ == "InternalCoordinates" and new.spec["babbling"]["coords"] == "psi"
    assert new.spec["learner"]["class"].endswith("LocallyLinearMap")     # the model, learning in psi
    same_run(new, build(new.spec), x)
    for _ in range(30):
        new.loop.sample()
        was.loop.sample()
    same_run(new, was, x)


def test_per_type_keys(tmp_path):
    with pytest.raises(C.ConfigError, match="plant.dof does not apply to plant type 'urdf'"):
        C.validate({"plant": {"urdf": str(URDF5), "ee": "tip", "dof": 3}})
    with pytest.raises(C.ConfigError, match="unknown key plant.'size'; known for plant type 'bha'"):
        C.validate({"plant": {"type": "bha", "size": 3}})
    with pytest.raises(C.ConfigError, match="learner.hidden does not apply to learner type 'llm'"):
        C.validate({"learner": {"hidden": [8]}})
    assert C.validate({"plant": {"type": "planar", "dof": 3}, "learner": {"type": "mlp", "hidden": [8]}})


class TwoLink(Plant):
    """A new plant, as a user writes it: two links of lengths l1, l2 in the plane."""

    def __init__(self, l1: float = 0.6, l2: float = 0.4, home=(0.3, 1.2), dtype=torch.float32):
        super().__init__(2, 2, home, dtype=dtype)
        self.l1, self.l2 = float(l1), float(l2)

    def forward(self, q):
        a, b = q[..., 0], q[..., 0] + q[..., 1]
        return torch.stack((self.l1 * a.cos() + self.l2 * b.cos(), self.l1 * a.sin() + self.l2 * b.sin()), -1)

    def describe(self):
        return {"type": "TwoLink", "l1": self.l1, "l2": self.l2, "home": self.home.tolist()}


class TwoLinkType(PlantType):
    """... and how a [plant] section describes and builds it; registered in PLANTS, that is all."""

    name, described_as = "twolink", "TwoLink"
    keys = {"type": str, "l1": float, "l2": float, "home": list}
    identity = ("l1", "l2")
    chain = True

    def build(self, sec, dtype):
        return TwoLink(sec.get("l1", 0.6), sec.get("l2", 0.4), sec.get("home", (0.3, 1.2)), dtype=dtype)


def test_a_new_plant_type_is_one_class_and_its_registration(monkeypatch, tmp_path):
    monkeypatch.setitem(PLANTS, "twolink", TwoLinkType())
    cfg = {"plant": {"type": "twolink", "l1": 0.5}, "goals": {"x": [0.4, 0.6], "y": [0.3, 0.5]},
           "learner": {"radius": 0.1}, "run": {"trials": 2}}
    run = build(cfg)
    home = torch.tensor([0.3, 1.2]).tolist()                              # float32, as the plant holds it
    assert run.plant.l1 == 0.5 and run.spec["plant"] == {"type": "twolink", "l1": 0.5, "l2": 0.4, "home": home}
    d0 = measures(run.plant, run.learner, run.goals)["dx"]
    run.loop.run_movements(20)
    assert bool((measures(run.plant, run.learner, run.goals)["dx"] < d0).all())   # it learns
    save_checkpoint(tmp_path / "c.pt", run.loop, cfg)
    x = torch.rand(2, 3, 2, generator=torch.Generator().manual_seed(2))
    same_run(run, restore(tmp_path / "c.pt"), x)
    with pytest.raises(CheckpointError, match="differs in l1"):
        restore(tmp_path / "c.pt", plant=TwoLink(0.6))


@pytest.mark.parametrize("preset", ["planar5", "bha"])
def test_llm_run_default_rule_is_blend_and_a_preset_can_pin_another(preset):
    """A preset without a rule gets the run default "blend" (issue 11); `rule = ...` in [learner] overrides it,
    and the constructor's own default stays "local" (old checkpoints record it)."""
    from gbtorch.learners.llm import LocallyLinearMap

    cfg = C.load_preset(ROOT / "robots" / f"{preset}.toml")
    cfg["run"]["trials"] = 1
    assert "rule" not in cfg["learner"] and build(cfg).model.rule == "blend"      # the model: the LLM (on psi)
    cfg["learner"]["rule"] = "gradient"
    assert build(cfg).model.rule == "gradient"
    assert LocallyLinearMap(1, 2, 2, [0.0, 0.0], [0.0, 0.0]).rule == "local"


def test_mlp_run_default_minibatch_and_the_constructor_default():
    """[learner] type = "mlp" gets the run default batch 1024 (issue 11), a preset's batch wins, and the MLP
    constructor keeps 64 (what old checkpoints recorded)."""
    from gbtorch.learners.mlp import MLP

    cfg = C.load_preset(ROOT / "robots" / "planar5.toml")
    cfg["run"]["trials"] = 1
    cfg["learner"] = {"type": "mlp"}
    assert build(cfg).model.config()["batch"] == 1024
    cfg["learner"]["batch"] = 32
    assert build(cfg).model.config()["batch"] == 32
    assert MLP(1, 2, 2).config()["batch"] == 64


def test_mlp_issue29_run_defaults_and_average_zero():
    """The issue 29 run defaults reach the MLP; the constructor's stay off (old checkpoints); average = 0 is off."""
    from gbtorch.learners.mlp import MLP

    cfg = C.load_preset(ROOT / "robots" / "planar5.toml")
    cfg["run"]["trials"] = 1
    cfg["learner"] = {"type": "mlp"}
    got = build(cfg).model.config()
    assert {k: got[k] for k in ("late_after", "late_batch", "late_every", "weighted_replay", "kernel", "average",
                                "average_after")} == {"late_after": 625, "late_batch": 32, "late_every": 2,
                                                      "weighted_replay": True, "kernel": "manual", "average": 0.998,
                                                      "average_after": 2500}
    cfg["learner"] = {"type": "mlp", "average": 0, "kernel": "autograd"}
    model = build(cfg).model
    assert model.average is None and model.kernel == "autograd" and "a0" not in model.state_dict()
    old = MLP(1, 2, 2)
    assert (old.late_batch, old.average, old.weighted_replay, old.kernel) == (None, None, False, "autograd")
