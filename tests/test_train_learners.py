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


def test_unknown_learner_key_for_type_is_an_error(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('[plant]\ntype = "planar"\ndof = 3\n[goals]\nx = [0.3]\ny = [0.1]\n[learner]\ntype = "poly"\nradius = 0.1\n')
    rc = train.main([str(p), "--trials", "1", "--movements", "1", "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    assert rc == 2
