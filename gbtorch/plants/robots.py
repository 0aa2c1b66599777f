"""Shipped robots by short name: URDFs inside the optional `robots` extra, resolved offline.

    pip install -e .[robots]        # example-robot-data (UR, Panda, xArm, Z1, Kinova, SO-101, Baxter,
                                    # Talos, iCub, Romeo, G1, human, ...) and pybullet (pybullet_data:
                                    # KUKA iiwa, Panda)

`resolve_urdf("ur5")` -> the file path inside the installed wheel; `resolve_urdf("some/file.urdf")`
returns the path itself. Nothing is ever downloaded: the files ship inside the wheels. Meshes are
never loaded (the plant reads kinematics only), so `package://` mesh URIs need no ROS setup.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
from pathlib import Path

# short name -> (source, path inside the source's data directory)
_ERD = "example-robot-data"
_PYB = "pybullet_data"
ROBOTS: dict[str, tuple[str, str]] = {
    "ur3": (_ERD, "ur_description/urdf/ur3_robot.urdf"),
    "ur5": (_ERD, "ur_description/urdf/ur5_robot.urdf"),
    "ur5_limited": (_ERD, "ur_description/urdf/ur5_joint_limited_robot.urdf"),
    "ur10": (_ERD, "ur_description/urdf/ur10_robot.urdf"),
    "panda": (_ERD, "panda_description/urdf/panda.urdf"),
    "xarm7": (_ERD, "xarm_description/urdf/xarm7.urdf"),
    "z1": (_ERD, "z1_description/urdf/z1.urdf"),
    "kinova": (_ERD, "kinova_description/robots/kinova.urdf"),
    "so101": (_ERD, "so_arm_description/urdf/so101.urdf"),
    "so100": (_ERD, "so_arm_description/urdf/so100.urdf"),
    "baxter": (_ERD, "baxter_description/urdf/baxter.urdf"),
    "talos": (_ERD, "talos_data/robots/talos_reduced.urdf"),
    "talos_full": (_ERD, "talos_data/robots/talos_full_v2.urdf"),
    "talos_left_arm": (_ERD, "talos_data/robots/talos_left_arm.urdf"),
    "icub": (_ERD, "icub_description/robots/icub.urdf"),
    "icub_reduced": (_ERD, "icub_description/robots/icub_reduced.urdf"),
    "romeo": (_ERD, "romeo_description/urdf/romeo.urdf"),
    "g1": (_ERD, "g1_description/urdf/g1_29dof_rev_1_0.urdf"),
    "human": (_ERD, "human_description/robots/human.urdf"),
    "tiago": (_ERD, "tiago_description/robots/tiago.urdf"),
    "pr2": (_ERD, "pr2_description/urdf/pr2.urdf"),
    "iiwa": (_PYB, "kuka_iiwa/model.urdf"),
    "kuka_iiwa": (_PYB, "kuka_iiwa/model.urdf"),
    "panda_pybullet": (_PYB, "franka_panda/panda.urdf"),
}

_INSTALL = {_ERD: "example-robot-data", _PYB: "pybullet"}


def data_dir(source: str) -> Path:
    """The installed data directory of `source` ("example-robot-data" or "pybullet_data")."""
    if source == _ERD:
        try:
            dist = importlib.metadata.distribution("example-robot-data")
        except importlib.metadata.PackageNotFoundError:
            raise FileNotFoundError(
                "robot URDFs from example-robot-data are not installed: pip install -e .[robots] "
                "(or pip install example-robot-data)") from None
        p = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    elif source == _PYB:
        spec = importlib.util.find_spec("pybullet_data")   # the data package only; pybullet itself is not imported
        if spec is None or not spec.submodule_search_locations:
            raise FileNotFoundError("robot URDFs from pybullet_data are not installed: pip install -e .[robots] "
                                    "(or pip install pybullet)")
        p = Path(list(spec.submodule_search_locations)[0])
    else:
        raise ValueError(f"unknown robot data source {source!r}")
    if not p.is_dir():
        raise FileNotFoundError(f"{_INSTALL[source]} is installed but its data directory {p} is missing")
    return p


def available() -> dict[str, bool]:
    """Short name -> whether its package is installed."""
    ok = {}
    for src in (_ERD, _PYB):
        try:
            data_dir(src)
            ok[src] = True
        except FileNotFoundError:
            ok[src] = False
    return {name: ok[src] for name, (src, _) in ROBOTS.items()}


def resolve_urdf(name_or_path) -> Path:
    """A shipped robot's short name (see ROBOTS) or a path to a URDF file -> an existing file path."""
    s = str(name_or_path)
    p = Path(s).expanduser()
    if p.is_file():
        return p
    key = s.strip().lower()
    for prefix in ("robot:", "robots:"):
        if key.startswith(prefix):
            key = key[len(prefix):]
    if key in ROBOTS:
        src, rel = ROBOTS[key]
        f = data_dir(src) / rel
        if not f.is_file():
            raise FileNotFoundError(f"robot {key!r}: {f} is missing from the installed {_INSTALL[src]}")
        return f
    if p.suffix.lower() in (".urdf", ".xml") or "/" in s or "\\" in s:
        raise FileNotFoundError(f"URDF file not found: {p}")
    raise FileNotFoundError(f"unknown robot {s!r}: neither a file nor a shipped robot; "
                            f"shipped (pip install -e .[robots]): {', '.join(sorted(ROBOTS))}")
