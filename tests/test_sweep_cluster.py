"""gbtorch sweep on a real two-node Ray cluster on this machine (tests/ray_nodes.py: a head and a worker node, one
CPU each, `ray start` with their own --temp-dir and ports): both nodes run cells; the worker's raylet killed
mid-cell, Ray Tune retries the cell on the head and it resumes from its checkpoint.pt, every cell equal to a run of
it alone; the head lost, one line naming the address, and the same command resumes once a head is back; a node
that does not see --out is named. Opt-in (about 3 minutes on 2 cores): GBTORCH_CLUSTER_TESTS=1."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from ray_nodes import ENV, Cluster  # noqa: E402
from test_sweep import read_csv, sweep_file  # noqa: E402

import train as T  # noqa: E402
from gbtorch import sweep as S  # noqa: E402

pytestmark = pytest.mark.skipif(os.environ.get("GBTORCH_CLUSTER_TESTS") != "1",
                                reason="two-node Ray cluster tests (about 3 min): set GBTORCH_CLUSTER_TESTS=1")
RUN = {"seconds", "samples_per_s", *S.report.RUN_COLS}


@pytest.fixture
def cluster():
    pytest.importorskip("ray")
    c = Cluster().start()
    try:
        c.add()
        yield c
    finally:
        c.stop()


def sweep(spec_file, out, address, slow=0.0):
    return subprocess.Popen([sys.executable, "-m", "gbtorch", "sweep", str(spec_file), "--out", str(out), "--address",
                             address, "--max-concurrent", "2", "--no-plots"], cwd=ROOT, text=True,
                            env={**os.environ, **ENV, "GBTORCH_SWEEP_SLOW": str(slow)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def log(out, cid):
    p = out / "cells" / cid / "log.txt"
    return p.read_text().splitlines() if p.is_file() else []


def wait(pred, p, timeout=120, what=""):
    t0 = time.time()
    while not pred():
        if p.poll() is not None:
            pytest.fail(f"the sweep ended before {what}: {p.communicate()}")
        if time.time() - t0 > timeout:
            p.kill()
            pytest.fail(f"never {what}")
        time.sleep(0.05)


def same_as_alone(tmp_path, spec, out):
    """Every cell's metrics.csv equals the cell run alone, byte for byte, and sweep.csv's rows equal the rows of
    those lone runs (how each cell ran aside: timing, node, attempts)."""
    rows = read_csv(out / "sweep.csv")
    assert [r["cell"] for r in rows] == [S.cell_id(c) for c in spec["cells"]]
    for cell, row in zip(spec["cells"], rows):
        ref = tmp_path / "alone" / S.cell_id(cell)
        if not ref.is_dir():
            T.train(S.cell_config(spec, cell), ref, quiet=True, plots=False)
        assert (out / "cells" / S.cell_id(cell) / "metrics.csv").read_bytes() == (ref / "metrics.csv").read_bytes()
        want = S.cell_row(spec, cell, ref)
        assert {k: v for k, v in row.items() if k not in RUN} == \
            {k: "" if v is None else str(v) for k, v in want.items() if k not in RUN}, cell
    return rows


def test_cells_on_both_nodes_and_a_node_blind_to_out(tmp_path, cluster):
    spec_file, out = sweep_file(tmp_path), tmp_path / "out"
    spec = S.load_sweep(spec_file, out=out)
    t0 = time.time()
    p = sweep(spec_file, out, cluster.address, slow=0.3)
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err
    print(f"4 cells on 2 nodes: {time.time() - t0:.0f} s")
    rows = same_as_alone(tmp_path, spec, out)
    ids = {n for n, _ in cluster.node_ids()}
    assert len(ids) == 2 and {r["node_id"] for r in rows} == ids, (ids, [r["node_id"] for r in rows])
    assert all(r["node_host"] and r["attempts"] == "1" and r["resumed_from"] == "" for r in rows), rows

    # a third node whose file system is not the driver's (a machine with a local directory at --out's path)
    cluster.add("blind", env={S.cluster.TEST_ROOT: str(tmp_path / "elsewhere")})
    blind = ({n for n, _ in cluster.node_ids()} - ids).pop()
    before = sorted(out.rglob("*"))
    p = sweep(spec_file, out, cluster.address)
    _, err = p.communicate(timeout=120)
    lines = [ln for ln in err.splitlines() if not ln.startswith(("20", "["))]  # Ray's own dated log lines aside
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert f"--out {out} is not shared with node {blind[:12]}" in lines[0], lines[0]
    assert sorted(out.rglob("*")) == before


def test_worker_node_lost_mid_cell_cell_resumes_on_the_head(tmp_path, cluster):
    spec_file, out = sweep_file(tmp_path), tmp_path / "out"
    spec = S.load_sweep(spec_file, out=out)
    ids = [S.cell_id(c) for c in spec["cells"]]
    worker = [n for n, head in cluster.node_ids() if not head][0]
    p = sweep(spec_file, out, cluster.address, slow=1.0)

    def mid_cell_on_worker():  # a cell on the worker node past its first checkpoint.pt, not finished
        return [i for i in ids if any(ln == f"node {worker}" or ln.startswith(f"node {worker} ") for ln in log(out, i)[-2:])
                and (out / "cells" / i / "checkpoint.pt").is_file() and not (out / "cells" / i / "cell.json").is_file()]
    wait(mid_cell_on_worker, p, what="a cell on the worker node between checkpoints")
    lost = mid_cell_on_worker()[0]
    t0 = time.time()
    cluster.kill_raylet("worker")
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err
    print(f"after the worker's raylet was killed the sweep took {time.time() - t0:.0f} s more")
    rows = same_as_alone(tmp_path, spec, out)
    row = {r["cell"]: r for r in rows}[lost]
    lines = log(out, lost)
    resumed = [ln for ln in lines if ln.startswith("resume from checkpoint.pt at sample ")]
    assert len(resumed) == 1 and int(resumed[0].split()[-1]) > 0, lines
    assert row["attempts"] == "2" and row["resumed_from"] == "checkpoint.pt at sample " + resumed[0].split()[-1], row
    assert row["node_id"] != worker, row  # finished on the surviving node
    assert all(r["attempts"] == "1" for c, r in ((r["cell"], r) for r in rows) if c != lost), rows


def test_head_lost_one_line_then_the_same_command_resumes(tmp_path, cluster):
    spec_file, out = sweep_file(tmp_path), tmp_path / "out"
    spec = S.load_sweep(spec_file, out=out)
    ids = [S.cell_id(c) for c in spec["cells"]]
    cells = out / "cells"
    p = sweep(spec_file, out, cluster.address, slow=1.0)
    wait(lambda: any((cells / i / "cell.json").is_file() for i in ids), p, what="a finished cell")
    t0 = time.time()
    cluster.kill("head")  # SIGKILL of the head's process group: GCS, raylet, the cells on it
    _, err = p.communicate(timeout=60)
    took = time.time() - t0
    errors = [ln for ln in err.splitlines() if ln.startswith("error")]
    assert p.returncode == 1 and len(errors) == 1, err
    assert errors[0].startswith(f"error: --address {cluster.address}: lost the Ray cluster's head"), errors
    assert err.rstrip().endswith(errors[0]), err  # the last word
    assert took < 15, took
    finished = [i for i in ids if (cells / i / "cell.json").is_file()]
    assert finished and len(finished) < len(ids), finished
    stamps = {i: {f: (cells / i / f).stat().st_mtime_ns for f in ("metrics.csv", "checkpoint.pt", "cell.json")}
              for i in finished}
    assert [r["cell"] for r in read_csv(out / "sweep.csv")] == [i for i in ids if i in finished]

    cluster.kill("worker")
    cluster.start()  # the head back at the same address, and a worker
    cluster.add()
    p = sweep(spec_file, out, cluster.address)
    _, err = p.communicate(timeout=240)
    assert p.returncode == 0, err
    assert "sweep: resuming" in err, err
    for i in finished:  # not run again
        assert {f: (cells / i / f).stat().st_mtime_ns for f in stamps[i]} == stamps[i], i
        assert [ln for ln in log(out, i) if not ln.startswith(("node ", "skip"))] == ["start"], log(out, i)
    same_as_alone(tmp_path, spec, out)
    print(json.dumps({"head lost -> exit": round(took, 1)}))
