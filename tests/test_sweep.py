"""gbtorch.sweep on a local Ray instance: a 2x2 sweep (2 trials, 5 movements) killed by a real signal in the
middle of a cell, re-run: finished cells are not run again, the interrupted cell resumes from its checkpoint.pt,
and every cell equals an uninterrupted run of it; sweep.csv equals the cells' own summary.json. Bad input is a
one-line error that leaves nothing behind."""
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train as T  # noqa: E402
from gbtorch import sweep as S  # noqa: E402

SWEEP = """
name = "tiny"
preset = "planar5"
trials = 2
movements = 5
eval_every = 1
checkpoint_every = 1
at = [2]
max_concurrent = 1
[grid]
preset = ["planar2", "planar5"]
babbling.lr = [0.1, 0.5]
"""
TIMING = {"seconds", "samples_per_s", *S.report.RUN_COLS}  # how a cell ran: timing, node, attempts


def sweep_file(tmp_path, text=SWEEP, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def log_lines(path):
    """A cell's log.txt without its "node ID HOST" lines (where each start ran)."""
    return [ln for ln in path.read_text().splitlines() if not ln.startswith("node ")]


def run_sweep(*argv, env=None, **kw):
    return subprocess.Popen([sys.executable, "-m", "gbtorch.sweep", *map(str, argv), "--no-plots"], cwd=ROOT,
                            env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_sweep_killed_resumed_equals_uninterrupted(tmp_path):
    pytest.importorskip("ray")
    spec_file, out = sweep_file(tmp_path), tmp_path / "out"
    spec = S.load_sweep(spec_file, out=out)
    ids = [S.cell_id(c) for c in spec["cells"]]
    cells = out / "cells"

    # 1. run with a slowed-down cell loop, SIGTERM once a cell is finished and another is between checkpoints
    p = run_sweep(spec_file, "--out", out, env={"GBTORCH_SWEEP_SLOW": "0.4"})
    t0 = time.time()
    while time.time() - t0 < 120:
        done = [i for i in ids if (cells / i / "cell.json").is_file()]
        mid = [i for i in ids if (cells / i / "checkpoint.pt").is_file() and i not in done]
        if done and mid:
            break
        assert p.poll() is None, p.communicate()
        time.sleep(0.05)
    else:
        p.kill()
        pytest.fail("the sweep never reached a finished and a running cell")
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "re-run the same command" in err
    finished = [i for i in ids if (cells / i / "cell.json").is_file()]
    interrupted = [i for i in ids if (cells / i / "checkpoint.pt").is_file() and i not in finished]
    assert finished and interrupted, (finished, interrupted)
    stamps = {i: {f: (cells / i / f).stat().st_mtime_ns for f in ("summary.json", "checkpoint.pt", "metrics.csv")}
              for i in finished}
    assert [r["cell"] for r in read_csv(out / "sweep.csv")] == [i for i in ids if i in finished]

    # 2. the same command again: finished cells are left alone, the interrupted one resumes
    p = run_sweep(spec_file, "--out", out)
    _, err = p.communicate(timeout=180)
    assert p.returncode == 0, err
    for i in finished:
        assert log_lines(cells / i / "log.txt") == ["start"], i
        assert {f: (cells / i / f).stat().st_mtime_ns for f in stamps[i]} == stamps[i], i
    for i in interrupted:
        log = log_lines(cells / i / "log.txt")
        assert log[0] == "start" and log[1].startswith("interrupted at sample"), log
        assert log[2].startswith("resume from checkpoint.pt at sample ") and int(log[2].split()[-1]) > 0, log
        row = [r for r in read_csv(out / "sweep.csv") if r["cell"] == i][0]
        assert (row["attempts"], row["resumed_from"]) == ("2", "checkpoint.pt at sample " + log[2].split()[-1]), row
    for r in read_csv(out / "sweep.csv"):
        assert r["node_id"] and r["node_host"], r  # the local Ray instance's one node

    # 3. every cell equals an uninterrupted run of it (train.py's train() on the cell's config)
    rows = read_csv(out / "sweep.csv")
    assert [r["cell"] for r in rows] == ids
    for cell, row in zip(spec["cells"], rows):
        ref = tmp_path / "ref" / S.cell_id(cell)
        T.train(S.cell_config(spec, cell), ref, quiet=True, plots=False)
        mine = cells / S.cell_id(cell)
        assert (mine / "metrics.csv").read_bytes() == (ref / "metrics.csv").read_bytes(), cell
        want = S.cell_row(spec, cell, ref)
        assert {k: v for k, v in row.items() if k not in TIMING} == \
            {k: "" if v is None else str(v) for k, v in want.items() if k not in TIMING}, cell
        # sweep.csv against the cell's own summary.json and metrics.csv
        summary = json.loads((mine / "summary.json").read_text())
        assert not summary["interrupted"]
        for k in ("S50", "S90", "dx0_median", "dx_final_median", "seconds", "trials", "movements"):
            assert row[k] == ("" if summary[k] is None else str(summary[k])), k
        m = read_csv(mine / "metrics.csv")
        at2 = [r for r in m if float(r["movement"]) == 2][0]
        assert float(row["dx2_median"]) == float(at2["dx_median"]) and float(row["dx2_q90"]) == float(at2["dx_q90"])
        assert float(row["home_final_median"]) == float(m[-1]["home_median"])
        assert row["babbling.lr"] == str(cell["babbling.lr"]) and row["lr"] == str(cell["babbling.lr"])
        assert row["m"] == {"planar2": "2", "planar5": "5"}[cell["preset"]]
        assert (out / "tensorboard" / S.cell_id(cell)).is_dir()


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("text, argv, words", [
    (SWEEP.replace("babbling.lr", "babbling.lrr"), [], ["unknown parameter path 'babbling.lrr'", "known in [babbling]"]),
    (SWEEP.replace("babbling.lr", "robot.lr"), [], ["unknown parameter path 'robot.lr'"]),
    (SWEEP.replace("[0.1, 0.5]", "[]"), [], ["grid babbling.lr is empty"]),
    (SWEEP.replace("[0.1, 0.5]", '[0.1, "fast"]'), [], ["grid babbling.lr values must be number, got str 'fast'"]),
    (SWEEP.replace('"planar2", ', '"planar2", 7, '), [], ["grid preset values must be", "got int 7"]),
    (SWEEP.replace('"planar2"', '"planar3000"'), [], ["preset 'planar3000' not found"]),
    (SWEEP.replace("[0.1, 0.5]", "[0.1, -0.5]"), [], ["babbling parameters out of range"]),
    (SWEEP, ["--address", "ray://127.0.0.1:{port}"], ["--address ray://127.0.0.1:", "cannot reach a Ray cluster"]),
])
def test_bad_input_one_line_nothing_written(tmp_path, capsys, text, argv, words):
    if argv:
        pytest.importorskip("ray")
    out = tmp_path / "out"
    argv = [a.format(port=free_port()) for a in argv]
    rc = S.main([str(sweep_file(tmp_path, text)), "--out", str(out), *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()


def test_node_that_does_not_see_out_is_named(tmp_path):
    """Issue 27 item 4: a probe task pinned to each node writes into --out; a node whose --out is not the driver's
    (here the local node with its file system re-rooted by the test hook) fails the command in one line naming it."""
    pytest.importorskip("ray")
    out = tmp_path / "out"
    p = run_sweep(sweep_file(tmp_path), "--out", out, env={S.cluster.TEST_ROOT: str(tmp_path / "elsewhere")})
    _, err = p.communicate(timeout=120)
    lines = [ln for ln in err.splitlines() if not ln.startswith(("20", "["))]  # Ray's own dated log lines aside
    assert p.returncode == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"error: --out {out} is not shared with node "), lines
    assert "(127.0.0.1" in lines[0] or ", the head)" in lines[0], lines
    assert "is not " + str(out / ".probe-") in lines[0] and "every node sees at the same path" in lines[0], lines
    assert not out.exists()
    assert list((tmp_path / "elsewhere").rglob(".probe-*")), "the probe ran on the node"


def test_gbtorch_sweep_is_the_front_door_to_gbtorch_sweep(tmp_path, capsys):
    """Issue 27 item 6: `gbtorch sweep ...` is gbtorch-sweep (it answered "unknown command 'sweep'" before)."""
    from gbtorch import cli

    bad = [str(sweep_file(tmp_path, SWEEP.replace("babbling.lr", "babbling.lrr"))), "--out", str(tmp_path / "out")]
    assert cli.main(["sweep", *bad]) == 2
    via_door = capsys.readouterr().err
    assert S.main(bad) == 2
    assert capsys.readouterr().err == via_door and "unknown parameter path 'babbling.lrr'" in via_door
    with pytest.raises(SystemExit):
        cli.main(["sweep", "--help"])
    assert capsys.readouterr().out.startswith("usage: gbtorch sweep ")


def test_other_sweep_in_out_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    spec = S.load_sweep(sweep_file(tmp_path), out=out)
    (out / "sweep.json").write_text(json.dumps({k: spec.get(k) for k in S.IDENTITY}))
    before = sorted(out.iterdir())
    with pytest.raises(S.C.ConfigError, match="holds another sweep .its trials differ"):
        S.check_out(S.load_sweep(sweep_file(tmp_path), out=out, trials=3))
    S.check_out(spec)  # the same sweep: fine
    assert sorted(out.iterdir()) == before


def test_without_ray_one_line(tmp_path):
    code = ("import sys; sys.modules['ray'] = None; from gbtorch import sweep; "
            f"sys.exit(sweep.main([{str(sweep_file(tmp_path))!r}, '--out', {str(tmp_path / 'o')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and 'pip install -e ".[sweep]"' in err, err
    assert not (tmp_path / "o").exists()


def test_shipped_sweeps_and_full_size():
    lr = S.load_sweep(ROOT / "robots" / "sweeps" / "lr.toml")
    assert [(c["preset"], c["babbling.lr"]) for c in lr["cells"]] == \
        [(p, e) for p in ("planar5", "planar20", "planar50") for e in (0.001, 0.01, 0.1, 0.5)]
    assert (lr["trials"], lr["movements"]) == (10, 2000)
    full = S.load_sweep(ROOT / "robots" / "sweeps" / "lr.toml", full=True)
    assert (full["trials"], full["movements"], len(full["cells"])) == (100, 100000, 12)
    dims = S.load_sweep(ROOT / "robots" / "sweeps" / "dims.toml")
    assert [S.cell_config(dims, c)["plant"]["urdf"].rsplit("/", 1)[-1] for c in dims["cells"]] == \
        [f"planar_{m}.urdf" for m in (2, 5, 10, 20, 50)]
    assert {c["babbling.lr"] for c in dims["cells"]} == {0.1}
    tiny = S.load_sweep(ROOT / "robots" / "sweeps" / "lr.toml", trials=2, movements=5, seeds=2)
    assert len(tiny["cells"]) == 24 and S.cell_config(tiny, tiny["cells"][1])["run"] == \
        {"trials": 2, "movements": 5, "eval_every": 10, "seed": 1}


def test_cell_row_speeds_and_quantiles(tmp_path):
    """cell_row's S(Q, 0.1 D0) for Q = 10..90% against a direct count over the trials' D^X curves (no Ray)."""
    import torch

    from gbtorch.checkpoint import load_checkpoint

    spec = S.load_sweep(sweep_file(tmp_path), out=tmp_path / "o", trials=4, movements=120)
    cell = spec["cells"][1]  # planar2, eta = 0.5
    d = tmp_path / "cell"
    summary = T.train(S.cell_config(spec, cell), d, quiet=True, plots=False)
    row = S.cell_row(spec, cell, d)
    hist = load_checkpoint(d / "checkpoint.pt")["history"]
    curve, marks = hist["curve"], hist["marks"]
    hit = (curve <= 0.1 * curve[0]).sum(1)  # trials within 10% of their own D0, per evaluation
    for q, need in ((10, 1), (25, 1), (50, 2), (75, 3), (90, 4)):  # of 4 trials
        first = [mk for mk, h in zip(marks, hit.tolist()) if h >= need]
        assert row[f"S{q}"] == (first[0] if first else None), q
    assert row["S10"] is not None and row["S10"] < row["S90"], row  # the check above is not all None
    assert row["S50"] == summary["S50"] and row["S90"] == summary["S90"]
    assert row["samples_per_s"] == round(4 * 120 * 25 / summary["seconds"], 1)
    assert row["units_final_median"] == float(load_checkpoint(d / "checkpoint.pt")["learner_state"]["count"]
                                              .float().median())
    assert torch.isfinite(curve).all()


def test_failing_cell_is_reported_not_called_an_interruption(tmp_path):
    """A cell that raises (here the LLM outgrows max_units) fails the sweep with exit 1, naming the error, and is
    started once; the other cell is in sweep.csv."""
    pytest.importorskip("ray")
    text = SWEEP.replace('preset = ["planar2", "planar5"]\n', "").replace("babbling.lr = [0.1, 0.5]",
                                                                          "learner.max_units = [1, 64]")
    text = text.replace('preset = "planar5"', 'preset = "planar5"\n').replace("[grid]", "[grid]\nlearner.capacity = [1]")
    out = tmp_path / "out"
    p = run_sweep(sweep_file(tmp_path, text), "--out", out, "--movements", "2", "--max-concurrent", "2")
    _, err = p.communicate(timeout=180)
    assert p.returncode == 1, err
    assert "error: a cell failed: " in err and "max_units=1" in err, err
    assert "1/2 cells failed" in err and "interrupted" not in err, err
    assert [r["cell"] for r in read_csv(out / "sweep.csv")] == ["learner.capacity=1,learner.max_units=64,seed=0"]
    # Ray Tune's retries (FailureConfig, for a lost node) do not run a cell that raised again in this command
    bad = out / "cells" / "learner.capacity=1,learner.max_units=1,seed=0"
    assert log_lines(bad / "log.txt") == ["start"] and "max_units=1" in (bad / "failed.txt").read_text()


def test_sweep_figures_written_with_unreached_cells(tmp_path):
    """The three figures are written, also where a grid value, or a whole panel (m = 20), never reached 0.1 D0."""
    pytest.importorskip("matplotlib")
    from gbtorch import plots

    rows = [{"cell": f"c{i}", "preset": p, "babbling.lr": lr, "m": m, "dx_final_median": 0.01 / lr ** 0.2,
             "home_final_median": 1.0 + lr, **{f"S{q}": None if lr < 0.01 or m == 20 else int(q / lr) for q in (10, 25, 50, 75, 90)}}
            for i, (p, m, lr) in enumerate((p, m, lr) for p, m in (("planar5", 5), ("planar20", 20))
                                           for lr in (0.001, 0.01, 0.1))]
    curves = {r["cell"]: ([0, 10, 100], [0.4, 0.1, r["dx_final_median"]]) for r in rows}
    files = plots.sweep_figures(rows, curves, "babbling.lr", ["preset"], tmp_path, title="t")
    assert [f.name for f in files] == ["sweep_speed.png", "sweep_final.png", "sweep_curves.png"]
    assert all(f.read_bytes()[:4] == b"\x89PNG" for f in files)
