"""Issue 23: one trial of a checkpoint as a plain inverse model (gbtorch.inverse_model), exported to TorchScript and
ONNX (gbtorch export), and checked where it runs. The four proofs run in fresh subprocesses against the checkpoint's
own learner (restore(...).learner, B trials at once), which is independent of the sliced modules:
- TorchScript loaded where gbtorch cannot be imported: the trial's actions to 1e-6 relative on 1000 goals;
- onnxruntime (neither gbtorch nor torch importable): to 1e-5, and the file passes onnx.checker;
- `gbtorch eval --model FILE`: the trial's D^X to 1e-5;
for llm, poly, mlp, the README's mynet (Ensemble), a user Learner subclass and the BHA preset (Algorithm 3, psi).
Relative error is max |a - b| / max |b| over all goals and actions."""
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

import gbtorch
from gbtorch import config as C
from gbtorch import export as E
from gbtorch import export_cli
from gbtorch.checkpoint import restore, save_checkpoint
from gbtorch.cli import main as gbtorch_main
from gbtorch.evaluate import measures
from gbtorch.spec.build import build

ROOT = Path(__file__).resolve().parents[1]
PLANAR5 = ROOT / "robots" / "planar5.toml"

USER_MODULES = {
    "mynet.py": '''
        from torch import nn


        def make_net(n, m):  # an ordinary single-trial network, (N, n) -> (N, m)
            return nn.Sequential(nn.Linear(n, 64), nn.Tanh(), nn.Linear(64, m))
        ''',
    "export_learners.py": '''
        import torch
        from torch import nn
        from gbtorch.learners.base import Learner


        class LinearInverse(Learner):
            """README's mylinear: g(x) = q_home + A (x - x_home) per trial."""

            def __init__(self, trials, in_dim, out_dim, home, x_home):
                super().__init__(trials, in_dim, out_dim)
                self.register_buffer("q0", torch.as_tensor(home, dtype=torch.float32))
                self.register_buffer("x0", torch.as_tensor(x_home, dtype=torch.float32))
                self.A = nn.Parameter(0.1 * torch.ones(trials, out_dim, in_dim))

            def forward(self, x):
                d = (x - self.x0).reshape(self.trials, -1, self.in_dim)
                return (self.q0 + d @ self.A.transpose(1, 2)).reshape(*x.shape[:-1], self.out_dim)


        class Frozen(LinearInverse):
            def forward(self, x):
                return super().forward(x) * float(1 + x.abs().max())     # a Python number: a trace freezes it


        class Erfinv(LinearInverse):
            def forward(self, x):
                return super().forward(x) + 0 * torch.erfinv(0 * x[..., :1])   # no ONNX translation
        ''',
}
LEARNERS = ("llm", "poly", "mlp", "mynet", "linear", "bha")
BLOCK = '''
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
'''


def _preset(learner: dict, trials: int = 3) -> dict:
    cfg = C.load_preset(PLANAR5)
    return {**cfg, "learner": learner, "run": {**cfg["run"], "trials": trials}}


def _user_learner(cls: str) -> dict:
    home = [-1.047197551197, 0.523598775598, 0.523598775598, 0.523598775598, 0.523598775598]
    return {"class": f"export_learners.{cls}", "args": {"trials": 3, "in_dim": 2, "out_dim": 5, "home": home,
                                                        "x_home": [0.5, 0.0]}}


CONFIGS = {
    "llm": (lambda: _preset({"type": "llm", "radius": 0.1}), 15),
    "poly": (lambda: _preset({"type": "poly", "degree": 3}), 10),
    "mlp": (lambda: _preset({"type": "mlp", "hidden": [16, 16], "batch": 32}), 4),
    "mynet": (lambda: _preset({"type": "mynet:make_net", "batch": 32}), 4),
    "linear": (lambda: _preset(_user_learner("LinearInverse")), 3),
    "frozen": (lambda: _preset(_user_learner("Frozen")), 1),
    "erfinv": (lambda: _preset(_user_learner("Erfinv")), 1),
    "bha": (lambda: {**C.load_preset(ROOT / "robots" / "bha.toml"), "run": {"trials": 3, "seed": 0}}, 6),
}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Checkpoints of short runs of every learner (user modules importable while building them)."""
    root = tmp_path_factory.mktemp("export")
    users = root / "user"
    users.mkdir()
    for name, text in USER_MODULES.items():
        (users / name).write_text(textwrap.dedent(text))
    sys.path.insert(0, str(users))
    for name in ("mynet", "export_learners"):
        sys.modules.pop(name, None)
    ckpts = {}
    for name, (cfg, movements) in CONFIGS.items():
        run = build(cfg())
        run.loop.run_movements(movements)
        ckpts[name] = save_checkpoint(root / f"{name}.pt", run.loop, cfg())
    yield root, ckpts
    sys.path.remove(str(users))


def _goals(r, n: int = 1000) -> torch.Tensor:
    """n goals: half uniform in the training goals' box, half in three times that box (mostly outside it)."""
    lo, hi = r.goals.min(0).values, r.goals.max(0).values
    u = torch.rand(n, r.goals.shape[1], generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    span = (hi - lo).double()
    g = torch.where(torch.arange(n)[:, None] < n // 2, lo + span * u, lo - span + 3 * span * u)
    return g.to(r.goals.dtype)


@pytest.fixture(scope="module")
def exported(work):
    """Both formats for every learner, with the checkpoint learner's own actions on 1000 goals and its D^X."""
    root, ckpts = work
    out = {}
    for name in LEARNERS:
        r = restore(ckpts[name], "cpu")
        model = gbtorch.inverse_model(ckpts[name], "median" if name == "poly" else "best", verbose=False)
        b = model.metadata["trial"]
        goals = _goals(r)
        with torch.no_grad():
            ref = r.learner(goals.expand(r.learner.trials, -1, -1))[b]
        dx = float(measures(r.plant, r.learner, r.goals)["dx"][b])
        files = {fmt: E.export(model, fmt, root / f"{name}.{'onnx' if fmt == 'onnx' else 'ts.pt'}")["file"]
                 for fmt in E.FORMATS}
        np.save(root / f"{name}.goals.npy", goals.numpy())
        out[name] = {"files": files, "ref": ref, "dx": dx, "trial": b, "model": model, "restored": r}
    return root, out


def _run(code: str, cwd: Path, timeout: int = 120) -> subprocess.CompletedProcess:
    kernels = {k: os.environ[k] for k in ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "OMP_NUM_THREADS") if k in os.environ}
    p = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                       env={"PATH": "/usr/bin:/bin", "HOME": str(cwd), **kernels})   # the parent's CPU kernels: the
    # comparison is the same arithmetic without gbtorch, not AVX-512 against scalar rounding
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def _rel(a, b) -> float:
    return E.relative_error(torch.as_tensor(np.asarray(a)), b)


def test_torchscript_runs_without_gbtorch(exported, tmp_path):
    root, ex = exported
    code = BLOCK.format(blocked={"gbtorch", "mynet", "export_learners"}) + textwrap.dedent(f'''
        for mod in ("gbtorch", "mynet", "export_learners"):
            try:
                __import__(mod)
                raise SystemExit(mod + " is importable")
            except ImportError:
                pass
        import numpy as np, torch
        for name in {list(LEARNERS)!r}:
            m = torch.jit.load("{root}/" + name + ".ts.pt")
            g = torch.from_numpy(np.load("{root}/" + name + ".goals.npy"))
            np.save("{tmp_path}/" + name + ".ts.npy", m(g).detach().numpy())
            np.save("{tmp_path}/" + name + ".ts1.npy", m(g[:1]).detach().numpy())
        ''')
    _run(code, tmp_path)
    for name in LEARNERS:
        ref = ex[name]["ref"]
        assert _rel(np.load(tmp_path / f"{name}.ts.npy"), ref) <= 1e-6, name
        assert _rel(np.load(tmp_path / f"{name}.ts1.npy"), ref[:1]) <= 1e-6, name      # the batch axis is dynamic


def test_onnxruntime_alone_gives_the_actions(exported, tmp_path):
    root, ex = exported
    code = BLOCK.format(blocked={"gbtorch", "torch", "mynet", "export_learners"}) + textwrap.dedent(f'''
        import json, numpy as np, onnx, onnxruntime as ort
        for name in {list(LEARNERS)!r}:
            f = "{root}/" + name + ".onnx"
            onnx.checker.check_model(onnx.load(f), full_check=True)
            s = ort.InferenceSession(f, providers=["CPUExecutionProvider"])
            g = np.load("{root}/" + name + ".goals.npy")
            np.save("{tmp_path}/" + name + ".onnx.npy", s.run(["actions"], {{"goals": g}})[0])
            np.save("{tmp_path}/" + name + ".onnx1.npy", s.run(["actions"], {{"goals": g[:1]}})[0])
            meta = json.loads(s.get_modelmeta().custom_metadata_map["gbtorch"])
            print(name, meta["trial"])
        ''')
    trials = dict(line.split() for line in _run(code, tmp_path).stdout.split("\n") if line)
    for name in LEARNERS:
        ref = ex[name]["ref"]
        assert _rel(np.load(tmp_path / f"{name}.onnx.npy"), ref) <= 1e-5, name
        assert _rel(np.load(tmp_path / f"{name}.onnx1.npy"), ref[:1]) <= 1e-5, name
        assert int(trials[name]) == ex[name]["trial"]


def test_eval_model_reproduces_the_trials_dx(exported, tmp_path):
    root, ex = exported
    files = [ex[name]["files"][fmt] for name in LEARNERS for fmt in E.FORMATS]
    code = textwrap.dedent(f'''
        import contextlib, io, json
        from gbtorch.cli import main
        for f in {files!r}:
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                assert main(["eval", "--model", f, "--json"]) == 0
            print(json.dumps({{"file": f, "dx": json.loads(buf.getvalue())["dx"]["per_trial"]}}))
        ''')
    got = [json.loads(line) for line in _run(code, tmp_path, 240).stdout.splitlines() if line.startswith("{")]
    assert len(got) == len(files)
    for res, f in zip(got, files):
        name = Path(f).name.split(".")[0]
        assert res["dx"][0] == pytest.approx(ex[name]["dx"], rel=1e-5), f


def test_the_llm_export_holds_the_trials_current_units(exported):
    _, ex = exported
    r, model = ex["llm"]["restored"], ex["llm"]["model"]
    count = int(r.model.count[ex["llm"]["trial"]])
    assert 1 < count < r.model.capacity                 # the trial grew, and the unused slots are left out
    assert model.core.P.shape[1] == count
    bha = ex["bha"]["model"].core
    assert type(bha).__name__ == "InternalTrial" and bha.inner.P.shape[1] == int(ex["bha"]["restored"].model.count[
        ex["bha"]["trial"]])


def test_choose_trial_best_median_index():
    from gbtorch.inverse import choose_trial

    dx = torch.tensor([0.3, 0.1, 0.2, 0.4])
    assert choose_trial(dx, "best") == (1, "best")
    assert choose_trial(dx, "median") == (2, "median")           # sorted 0.1 0.2 0.3 0.4: the lower median
    assert choose_trial(torch.tensor([0.5, 0.1, 0.3]), "median") == (2, "median")
    assert choose_trial(dx, 3) == (3, "given") and choose_trial(dx, "0") == (0, "given")
    assert choose_trial(torch.tensor([0.2, float("inf"), 0.1]), "median") == (0, "median")   # a diverged trial sorts last


def test_metadata_inside_both_files_and_beside_them(exported, work):
    import hashlib

    import onnx

    _, ex = exported
    meta = ex["llm"]["model"].metadata
    r = ex["llm"]["restored"]
    urdf = ROOT / "urdf" / "planar_5.urdf"
    assert meta["urdf_sha256"] == hashlib.sha256(urdf.read_bytes()).hexdigest() and meta["urdf"].endswith("planar_5.urdf")
    assert (meta["effector"], meta["coords"], meta["joints"]) == ("tip", "xy", r.plant.joints)
    assert meta["home"] == pytest.approx(C.load_preset(PLANAR5)["plant"]["home"], abs=1e-6)
    assert meta["learner"] == "gbtorch.learners.llm.LocallyLinearMap" and meta["movements"] == 15
    assert meta["dx"] == pytest.approx(ex["llm"]["dx"], rel=1e-6) and meta["goals"] == r.goals.tolist()
    extra = {"gbtorch.json": ""}
    torch.jit.load(ex["llm"]["files"]["torchscript"], _extra_files=extra)
    props = {p.key: p.value for p in onnx.load(ex["llm"]["files"]["onnx"]).metadata_props}
    for fmt, inside in (("torchscript", extra["gbtorch.json"]), ("onnx", props["gbtorch"])):
        side = json.loads(Path(ex["llm"]["files"][fmt] + ".json").read_text())
        assert json.loads(inside) == side == {**meta, "file_format": fmt}
    bha = ex["bha"]["model"].metadata
    assert bha["learner_coords"] == "psi" and bha["plant"] == "bha" and len(bha["lower"]) == 9


def test_clamp_keeps_actions_within_the_limits(work):
    _, ckpts = work
    free = gbtorch.inverse_model(ckpts["bha"], 0, verbose=False)
    held = gbtorch.inverse_model(ckpts["bha"], 0, clamp=True, verbose=False)
    g = _goals(restore(ckpts["bha"], "cpu"))
    with torch.no_grad():
        q, qc = free(g), held(g)
    lo, hi = held.lower, held.upper
    assert ((q < lo) | (q > hi)).any()                        # the goals outside the box ask for more than the limits
    assert ((qc >= lo) & (qc <= hi)).all()
    assert torch.equal(qc, torch.maximum(torch.minimum(q, hi), lo))


def test_normalized_actions_come_out_in_joint_units(tmp_path):
    """A run that learned actions normalised by the joint limits (Sec. 5.4.3): the model gives joint values, and
    eval --model converts them back, so the D^X is the checkpoint's."""
    from gbtorch.eval import evaluate_model

    cfg = _preset({"type": "poly", "degree": 2})
    cfg["plant"] = {**cfg["plant"], "actions": "normalized", "lower": [-3.0] * 5, "upper": [2.5] * 5}
    run = build(cfg)
    run.loop.run_movements(3)
    ckpt = save_checkpoint(tmp_path / "n.pt", run.loop, cfg)
    model = gbtorch.inverse_model(ckpt, 1, verbose=False)
    r = restore(ckpt, "cpu")
    g = _goals(r, 50)
    with torch.no_grad():
        a = r.learner(g.expand(3, -1, -1))[1]
        assert torch.allclose(model(g), -0.25 + 2.75 * a, rtol=1e-6, atol=1e-6)    # centre + half * a
    assert model.metadata["actions"] == "normalized" and model.metadata["lower"] == [-3.0] * 5
    E.export(model, "torchscript", tmp_path / "n.ts")
    dx = float(measures(r.plant, r.learner, r.goals)["dx"][1])
    assert evaluate_model(tmp_path / "n.ts")["dx"]["per_trial"][0] == pytest.approx(dx, rel=1e-5)


def test_inverse_model_prints_the_choice(work, capsys):
    _, ckpts = work
    model = gbtorch.inverse_model(ckpts["poly"], "median")
    line = capsys.readouterr().err.strip()
    assert line.startswith(f"trial {model.metadata['trial']} of 3 (the median") and "mm" in line


def test_export_and_eval_from_the_front_door(work, tmp_path, capsys):
    _, ckpts = work
    out = tmp_path / "m.pt"
    p = subprocess.run([sys.executable, "-m", "gbtorch", "export", str(ckpts["llm"]), "--trial", "1", "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 0 and p.stdout.startswith("trial 1 of 3 (as given)") and "wrote" in p.stdout, p.stderr
    assert json.loads(Path(str(out) + ".json").read_text())["file_format"] == "torchscript"    # from the suffix
    assert gbtorch_main(["eval", "--model", str(out)]) == 0
    r = restore(ckpts["llm"], "cpu")
    dx = float(measures(r.plant, r.learner, r.goals)["dx"][1])
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("D^X over trials"))
    assert float(row.split()[3]) == pytest.approx(1000 * dx, abs=0.006)                       # the table's mean, mm
    held = ["--goals", "0.1:0.7:3,-0.3:0.3:3", "--json"]
    assert gbtorch_main(["eval", "--model", str(out), *held]) == 0
    copy = json.loads(capsys.readouterr().out)
    assert gbtorch_main(["eval", str(ckpts["llm"]), *held]) == 0
    orig = json.loads(capsys.readouterr().out)
    assert copy["goals"]["count"] == 9 and copy["dx"]["per_trial"][0] == pytest.approx(orig["dx"]["per_trial"][1], rel=1e-5)
    assert gbtorch_main(["--help"]) == 0 and "  export " in capsys.readouterr().out


def test_readme_using_examples_run(work, exported, tmp_path, monkeypatch, capsys):
    """README "Using the learned model": its two ```py blocks (test_readme runs the ```python ones in one namespace,
    these need a run and a file) run as written: the Python one in-process, the onnxruntime one without torch."""
    _, ckpts = work
    _, ex = exported
    text = (ROOT / "README.md").read_text()
    blocks = {m.group(1): c for c in re.findall(r"```py\n(.*?)```", text, re.S) if (m := re.match(r"# using: (\w+)", c))}
    assert list(blocks) == ["Python", "onnxruntime"]
    (tmp_path / "runs" / "latest").mkdir(parents=True)
    shutil.copy(ckpts["llm"], tmp_path / "runs" / "latest" / "checkpoint.pt")
    monkeypatch.chdir(tmp_path)
    env = {}
    exec(compile(blocks["Python"], "README.md", "exec"), env)
    r, b = ex["llm"]["restored"], ex["llm"]["trial"]
    goals = torch.tensor([[0.4, 0.1], [0.55, -0.2]])
    with torch.no_grad():
        assert E.relative_error(env["actions"], r.learner(goals.expand(3, -1, -1))[b]) <= 1e-6
    assert env["model"].metadata["trial"] == b
    shutil.copy(ex["llm"]["files"]["onnx"], tmp_path / "model.onnx")
    out = _run(BLOCK.format(blocked={"gbtorch", "torch"}) + blocks["onnxruntime"], tmp_path).stdout
    assert out.startswith("{'j1': ") and f"trial {b} D^X {ex['llm']['model'].metadata['dx']}" in out, out


# -- bad input (README "Bad input") ---------------------------------------------------------------------------
def fails(capsys, main, argv, *words):
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)


def test_bad_trial_and_format(work, tmp_path, capsys):
    _, ckpts = work
    out = tmp_path / "m.onnx"
    fails(capsys, export_cli.main, [ckpts["llm"], "--trial", "3", "--out", out], "--trial 3", "trials 0..2")
    fails(capsys, export_cli.main, [ckpts["llm"], "--trial", "worst", "--out", out], "best, median")
    fails(capsys, export_cli.main, [ckpts["llm"], "--format", "tflite", "--out", out], "'tflite'", "torchscript, onnx")
    fails(capsys, export_cli.main, [ckpts["llm"], "--out", tmp_path / "m.bin"], "give --format")
    assert not out.exists()


def test_not_a_gbtorch_export(work, tmp_path, capsys):
    import onnx

    _, ckpts = work
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model at all")
    bare = tmp_path / "bare.pt"
    lin = torch.nn.Linear(2, 5)
    torch.jit.save(torch.jit.trace(lin, torch.zeros(3, 2)), str(bare))
    torch.onnx.export(lin, (torch.zeros(3, 2),), str(tmp_path / "bare.onnx"), dynamo=False)
    assert not onnx.load(str(tmp_path / "bare.onnx")).metadata_props
    for f, why in ((junk, "neither TorchScript nor ONNX"), (ckpts["llm"], "a checkpoint is evaluated with"),
                   (bare, "TorchScript file without gbtorch metadata"), (tmp_path / "bare.onnx", "ONNX file without")):
        fails(capsys, gbtorch_main, ["eval", "--model", f], "is not a gbtorch export", why)
    fails(capsys, gbtorch_main, ["eval", "--model", tmp_path / "none.onnx"], "model file not found")


def test_untraceable_learner_names_the_op_or_line(work, tmp_path, capsys):
    _, ckpts = work
    fails(capsys, export_cli.main, [ckpts["erfinv"], "--out", tmp_path / "e.onnx"], "Erfinv", "ONNX", "op aten::erfinv")
    for fmt in E.FORMATS:
        fails(capsys, export_cli.main, [ckpts["frozen"], "--format", fmt, "--out", tmp_path / f"f.{fmt}"], "Frozen",
              "Python float", "export_learners.py:")
        assert not (tmp_path / f"f.{fmt}").exists()
    assert export_cli.main([str(ckpts["erfinv"]), "--out", str(tmp_path / "e.pt")]) == 0   # TorchScript has erfinv


def test_export_extra_missing(work, tmp_path):
    _, ckpts = work
    code = BLOCK.format(blocked={"onnx", "onnxruntime", "onnxscript"}) + textwrap.dedent(f'''
        from gbtorch.cli import main
        a = main(["export", "{ckpts['llm']}", "--out", "{tmp_path}/m.onnx"])
        b = main(["eval", "--model", "{tmp_path}/m.bin"])
        c = main(["export", "{ckpts['llm']}", "--out", "{tmp_path}/m.pt"])
        print(a, b, c)
        ''')
    (tmp_path / "m.bin").write_bytes(b"\x08\x07")
    p = _run(code, tmp_path)
    assert p.stdout.splitlines()[-1].split() == ["2", "2", "0"], p.stdout
    lines = [x for x in p.stderr.splitlines() if x.startswith("error:")]
    assert len(lines) == 2 and all('[export]' in x and 'pip install -e ".[export]"' in x for x in lines), p.stderr
