"""A sweep on a Ray cluster: every node must see --out (a probe file written by a task pinned to each node),
each cell records the node it ran on, and a lost head ends the command in one line (the experiment state under
--out lets the same command resume once the head is back)."""
from __future__ import annotations

import os
import re
import socket
import sys
import threading
import time
import uuid
from pathlib import Path

from .. import config as C

# tests only: a node whose processes have this variable sees the file system re-rooted there, as a machine
# whose --out is a local directory at the same path (the probe below must then name that node)
TEST_ROOT = "GBTORCH_TEST_NODE_ROOT"


def _probe(out: str, name: str, token: str) -> str:
    """On one node: write OUT/NAME holding TOKEN; returns where it wrote."""
    p = Path(os.environ.get(TEST_ROOT, "") + out) / name
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(token)
    except OSError as e:
        return f"cannot write {p} ({e.strerror})"
    return str(p)


def nodes(ray) -> list:
    """The alive nodes with CPUs, as (node id, address, is head)."""
    return [(n["NodeID"], n.get("NodeManagerAddress", "?"), "node:__internal_head__" in n.get("Resources", {}))
            for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0]


def check_storage(ray, out: Path, timeout: float = 120.0) -> int:
    """Fail in one line naming a node that does not see `out` at the same path (cells write there); returns
    the number of nodes checked. One task pinned to each node (NodeAffinitySchedulingStrategy, soft=False)
    writes a probe file that this process must then read back."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    probe = ray.remote(num_cpus=0)(_probe)
    todo = nodes(ray)
    token = uuid.uuid4().hex
    refs = [probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(nid, soft=False)).remote(
        str(out), f".probe-{nid[:12]}", token) for nid, _, _ in todo]
    try:
        where = ray.get(refs, timeout=timeout)
    except Exception as e:  # noqa: BLE001 - a node that cannot run a task is as bad as one that cannot see out
        raise C.ConfigError(f"--out {out}: the storage check on the cluster's nodes failed "
                            f"({str(e).strip().splitlines()[0][:200]})") from None
    try:
        for (nid, addr, head), w in zip(todo, where):
            p = out / f".probe-{nid[:12]}"
            seen = p.read_text() if p.is_file() else None
            if seen != token:
                what = w if w.startswith("cannot") else f"its probe file {w} is not {p} here"
                raise C.ConfigError(f"--out {out} is not shared with node {nid[:12]} ({addr}"
                                    f"{', the head' if head else ''}): {what}; --out must be a directory "
                                    "every node sees at the same path (NFS)")
    finally:
        for nid, _, _ in todo:
            (out / f".probe-{nid[:12]}").unlink(missing_ok=True)
    return len(todo)


def here() -> dict:
    """The node this cell runs on: sweep.csv's node_id and node_host."""
    import ray

    try:
        nid = ray.get_runtime_context().get_node_id()
        ip = ray.util.get_node_ip_address()
    except Exception:  # noqa: BLE001 - outside Ray (a cell called directly)
        nid, ip = "", ""
    return {"node_id": nid, "node_host": f"{socket.gethostname()}/{ip}" if ip else socket.gethostname()}


def head_of(address: str):
    """HOST, PORT of a cluster address (ray://HOST:PORT or HOST:PORT), None for auto/local."""
    m = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?:(\d+)/?", address or "")
    return (m.group(1), int(m.group(2))) if m else None


def watch_head(address: str, on_lost, every: float = 1.0, misses: int = 3) -> threading.Event:
    """A daemon thread that calls `on_lost(reason)` once the head stops answering at `address` (`misses`
    connection failures in a row, `every` s apart); set the returned event to stop watching."""
    stop = threading.Event()
    hp = head_of(address)
    if hp is None:
        return stop

    def loop():
        n = 0
        while not stop.wait(every):
            try:
                with socket.create_connection(hp, timeout=every):
                    n = 0
            except OSError as e:
                n += 1
                if n >= misses and not stop.is_set():
                    on_lost(e.strerror or type(e).__name__)
                    return

    threading.Thread(target=loop, name="gbtorch-sweep-head-watch", daemon=True).start()
    return stop


def head_lost_exit(address: str, out: Path, write_rows):
    """The watcher's action: write sweep.csv of the finished cells, one line, exit 1 at once (Ray's own
    reconnection would wait a minute and then kill this process with a page of log)."""

    def lost(reason):
        try:
            write_rows()
        except Exception:  # noqa: BLE001 - the line below matters more
            pass
        print(f"error: --address {address}: lost the Ray cluster's head ({reason}); the experiment is saved in "
              f"{out}: restart the head and re-run the same command to resume", file=sys.stderr, flush=True)
        os._exit(1)

    return lost


def wait_for(pred, timeout: float, every: float = 0.1) -> bool:
    """Poll `pred` until true or `timeout` s (a helper for the cluster tests and scripts)."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pred():
            return True
        time.sleep(every)
    return bool(pred())
