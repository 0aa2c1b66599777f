"""train.py selects the learner with --learner or the preset, and every learner bootstraps a little."""
import json

import pytest

import train


@pytest.mark.parametrize("learner,cls", [("llm", "LocallyLinearMap"), ("poly", "Polynomial"), ("mlp", "MLP")])
def test_learner_flag_selects_the_model(tmp_path, learner, cls):
    out = tmp_path / learner
    rc = train.main(["robots/planar5.toml", "--learner", learner, "--trials", "2", "--movements", "20",
                     "--eval-every", "10", "--out", str(out), "--quiet", "--no-plots"])
    assert rc == 0
    import torch

    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ck["learner_class"].endswith(cls)
    s = json.loads((out / "summary.json").read_text())
    assert s["dx_final_median"] < s["dx0_median"]  # 20 movements already move the model toward the goals


def _planar3_preset(tmp_path, learner_lines):
    """A valid planar 3-DOF preset: two goals whose box holds the home outcome (2/3, 0), so the goal check passes."""
    p = tmp_path / "p.toml"
    p.write_text('[plant]\ntype = "planar"\ndof = 3\n[goals]\nx = [0.64, 0.7]\ny = [-0.02, 0.03]\n[learner]\n' + learner_lines)
    return p


def test_unknown_learner_key_for_type_is_an_error(tmp_path, capsys):
    argv = ["--trials", "1", "--movements", "1", "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]
    ok = _planar3_preset(tmp_path, 'type = "poly"\n')
    assert train.main([str(ok), *argv]) == 0                  # the same run without the key is valid
    capsys.readouterr()
    bad = _planar3_preset(tmp_path, 'type = "poly"\nradius = 0.1\n')
    assert train.main([str(bad), *argv]) == 2
    err = capsys.readouterr().err
    assert "learner.radius does not apply to learner type 'poly'" in err, err
    assert "away from the goals" not in err
