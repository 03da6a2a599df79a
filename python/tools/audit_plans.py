#!/usr/bin/env python3
"""Independent outside audit of planned trajectories: do the robot and what it carries stay out
of the world?

    python3 python/tools/audit_plans.py --scenarios pick_place sorting --seeds 1-100 --out /tmp/audit
    python3 python/tools/audit_plans.py --scenarios pick_place --seeds 1-20 --out /tmp/audit --reuse
    python3 python/tools/audit_plans.py --plan-json /tmp/pp/plan.json            # audit one plan
    python3 python/tools/audit_plans.py --self-test                              # check the engine

For every (scenario, seed) it runs ``target/release/lgp plan scenarios/<name>.toml --seed N
--mode rlgp --out OUT/plans/<name>/seed_<N>`` (skipped with ``--reuse`` when that plan.json
exists) and audits the plan when its ``status`` is ``"solved"``.

What is checked
---------------
The trajectory (``trajectory.points`` of plan.json, joint space: ``base_x, base_y, base_yaw``
then URDF joints) is densified by linear interpolation between consecutive points so that no two
checked states are more than 1 cm of base travel, 1 cm of any prismatic joint or 1 degree of any
revolute joint (base yaw included; plan.json's yaw is unwrapped, so plain interpolation is right)
apart. In every state:

* robot: every robot link except the hand links (robot.toml ``[grasp] hand_links``) against
  every static body of the scene, every drawer part and knob, and every object not held;
* carried: the held object against the static world, the drawers, the other objects and the
  robot's non-hand links; while a drawer's knob is held, the drawer (five parts, knob and the
  objects riding in it) against the static world and the free objects.

A penetration deeper than 0.5 mm (``--threshold-mm``) is a violation. Self-collision is not
checked. Per plan the worst depth of each check is printed with the link/body pair and where
along the trajectory (``point`` = trajectory point index, fractional between points) it is.

World model, read here from the files (nothing is taken from the planner but plan.json)
------------------------------------------------------------------------------------------
* Static world: the scenario TOML read with ``tomllib`` following robots/SCENES.md: boxes,
  cylinders, trays (a 2-value position gets z from its support's top: the top of the support's
  bounding box, or centre z + thickness / 2 for a tray), cabinet parts.
* Drawers: an open box inside the drawer's outer ``size`` (a bottom and four walls 15 mm thick)
  plus the knob box at ``offset`` in the drawer frame; initially at ``opening`` along
  ``open_direction``. Between the knob's ``grasp`` and ``release`` events the drawer moves
  rigidly with the end-effector link (relative pose frozen at the grasp); released, it stays.
* Objects: boxes of the scenario's ``size``, starting at plan.json ``initial_objects`` (the
  scenario's own positions are randomised per seed and not used). At a ``grasp`` event the object
  is attached to robot.toml ``ee_link`` with the relative pose of that point; at its last
  ``release`` it rests at its ``final_objects`` pose (an object with ``in_drawer`` then rides with
  its drawer, at the final pose relative to the drawer's final pose); at an earlier release it
  falls straight down, levelled at its yaw, until it touches what is under it (at most 0.3 m;
  as released when nothing is).
* Robot: the URDF named by robot.toml, loaded in pybullet (fixed base) for forward kinematics.
  The URDF root sits at Translation(base_x, base_y, 0) * Rz(base_yaw). Joints named in the
  trajectory come from the point, robot.toml ``[fixed]`` joints from their values, mimic joints
  (URDF ``<mimic>``) follow their leader, other movable joints are 0 clamped to their limits.

Collision engine
----------------
Narrow-phase distances are pybullet's ``getClosestPoints``. pybullet gives every shape a 1 mm
collision margin that rounds box edges and corners (a corner-first penetration reads up to
0.73 mm too shallow) and the margin of URDF links (compound shapes) cannot be changed. So the
robot's collision geometry is re-read here from the URDF XML (box, cylinder, sphere) and each
element becomes its own margin-0 pybullet body, placed every state at (link frame from pybullet's
forward kinematics) * (element origin); the element count and shape types are cross-checked
against what pybullet itself loaded. All world bodies are margin-0 pybullet bodies too. An
axis-aligned bounding-box test prefilters the pairs. ``--self-test`` checks the engine on
known face, edge and corner penetrations.

Independence
------------
No code or data is shared with the planner: no Rust, no planner output besides plan.json, its
own scene reading, its own URDF collision parse, pybullet for kinematics and collision. The only
interpretation taken from the planner's side is the documented file formats (SCENES.md,
robot.toml, plan.json).

Output: one line per plan, a summary per scenario, the link/body pairs that ever penetrate, and
OUT/audit_results.json with every number.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing
import os
import subprocess
import sys
import time
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]

THRESHOLD_M = 0.0005  # a penetration deeper than this is a violation
BASE_STEP_M = 0.01  # densification: base travel in the plane between checked states
PRISMATIC_STEP_M = 0.01  # ... prismatic joint travel
REVOLUTE_STEP_RAD = math.radians(1.0)  # ... revolute joint (and base yaw) travel
DRAWER_WALL_M = 0.015  # thickness of a drawer's bottom and walls (SCENES.md)
CLEARANCE_WINDOW_M = 0.02  # the nearest approach is reported when closer than this
AABB_SLACK_M = CLEARANCE_WINDOW_M / 2 + 0.001  # bounding boxes are grown by this (each side)
# Certification between checked states (see Auditor.audit): bisect until no pair can hide a
# penetration deeper than CERTIFY_TOL_M.
CERTIFY_TOL_M = 1e-5
CERTIFY_ARC_FACTOR = 1.02  # path length / chord of a point between two nearby states, bound
CERTIFY_LEVER_M = 2.0  # lever arm bounding the path's bulge from its chord under rotation
CERTIFY_MAX_LEVEL = 14  # bisection depth per interval (1 / 16384 of it)
CERTIFY_MAX_STATES = 400  # extra states per interval; past it the interval counts as capped


class AuditError(Exception):
    """A problem with the inputs (scenario, robot, plan): reported, the plan is not audited."""


@contextlib.contextmanager
def quiet_c_output():
    """Silence pybullet's C-level prints (build banner, URDF importer warnings)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


try:
    with quiet_c_output():
        import pybullet as pb
except ImportError:  # pragma: no cover - reported to the user
    pb = None


# --------------------------------------------------------------------------------------------
# Rigid transforms (4x4 homogeneous matrices; quaternions are pybullet's x, y, z, w)
# --------------------------------------------------------------------------------------------


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def rot_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF convention: Rz(yaw) * Ry(pitch) * Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def transform(rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    t = np.eye(4)
    if rotation is not None:
        t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def inverse(t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    r = t[:3, :3].T
    out[:3, :3] = r
    out[:3, 3] = -r @ t[:3, 3]
    return out


def matrix_from_quat(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def transform_from_pose(position, quat) -> np.ndarray:
    return transform(matrix_from_quat(quat), position)


def quat_from_matrix(r: np.ndarray) -> list[float]:
    """Shepperd's method; returns x, y, z, w."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        q = [s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        q = [(r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s]
    n = math.sqrt(sum(c * c for c in q))
    return [c / n for c in q]


def rotation_angle(r: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0)))


# --------------------------------------------------------------------------------------------
# Shapes
# --------------------------------------------------------------------------------------------


@dataclass
class Shape:
    """A primitive: ``box`` (dims = half extents), ``cylinder`` along local z (dims = radius,
    half length) or ``sphere`` (dims = radius)."""

    kind: str
    dims: tuple[float, ...]

    def half_extents_world(self, rot: np.ndarray) -> np.ndarray:
        """Half extents of the world-axis-aligned bounding box for this rotation."""
        if self.kind == "box":
            return np.abs(rot) @ np.asarray(self.dims)
        if self.kind == "cylinder":
            radius, half_length = self.dims
            axis = rot[:, 2]
            return np.abs(axis) * half_length + radius * np.sqrt(np.clip(1.0 - axis * axis, 0, 1))
        radius = self.dims[0]
        return np.array([radius, radius, radius])

    def local_corners(self) -> np.ndarray:
        """Corners (8 x 4, homogeneous) of the shape's bounding box in its own frame."""
        if self.kind == "box":
            h = np.asarray(self.dims)
        elif self.kind == "cylinder":
            h = np.array([self.dims[0], self.dims[0], self.dims[1]])
        else:
            h = np.full(3, self.dims[0])
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return np.hstack([signs * h, np.ones((8, 1))])

    def max_displacement(self, pose_a: np.ndarray, pose_b: np.ndarray) -> float:
        """Bound on how far any point of the shape travels between two poses on the way the
        trajectory moves it: the largest corner chord (a rigid motion's displacement is convex
        in the point, so the box corners bound it), times CERTIFY_ARC_FACTOR, plus the bulge
        of a path that turns by the angle t, CERTIFY_LEVER_M * t^2 / 4."""
        if pose_a is pose_b:
            return 0.0
        c = self.local_corners()
        chord = float(np.max(np.linalg.norm((c @ pose_b.T - c @ pose_a.T)[:, :3], axis=1)))
        turn = rotation_angle(pose_b[:3, :3] @ pose_a[:3, :3].T)
        return CERTIFY_ARC_FACTOR * chord + CERTIFY_LEVER_M * turn * turn / 4

    def create(self) -> int:
        """A margin-0 static pybullet body of this shape (no collision-frame offset, so the
        shape is not wrapped in a compound and its margin can be set)."""
        if self.kind == "box":
            sid = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(self.dims))
        elif self.kind == "cylinder":
            sid = pb.createCollisionShape(
                pb.GEOM_CYLINDER, radius=self.dims[0], height=2 * self.dims[1]
            )
        else:
            sid = pb.createCollisionShape(pb.GEOM_SPHERE, radius=self.dims[0])
        body = pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=sid)
        pb.changeDynamics(body, -1, collisionMargin=0.0)
        return body


def box(size) -> Shape:
    return Shape("box", tuple(0.5 * float(s) for s in size))


# --------------------------------------------------------------------------------------------
# Scene (SCENES.md), read with tomllib
# --------------------------------------------------------------------------------------------


@dataclass
class Body:
    name: str
    shape: Shape
    pose: np.ndarray  # world from body


@dataclass
class Drawer:
    cabinet: str
    name: str
    knob: str
    size: np.ndarray
    world_from_closed: np.ndarray
    axis: np.ndarray
    travel: float
    opening: float
    parts: list[Body]  # the five parts and the knob, poses in the drawer frame

    def pose_at(self, opening: float) -> np.ndarray:
        return transform(None, opening * self.axis) @ self.world_from_closed


@dataclass
class Scene:
    path: Path
    name: str
    robot_dir: Path
    static: list[Body]
    drawers: list[Drawer]
    object_sizes: dict[str, np.ndarray]


def _numbers(where: str, value, lengths: tuple[int, ...]) -> list[float]:
    if not isinstance(value, list) or len(value) not in lengths:
        raise AuditError(f"{where}: expected a list of {' or '.join(map(str, lengths))} numbers")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise AuditError(f"{where}: expected numbers, got {value!r}")
    return [float(v) for v in value]


def _rotation(where: str, elem: dict, allow_rpy: bool = True) -> np.ndarray:
    if "yaw" in elem and "rpy" in elem:
        raise AuditError(f"{where}: both yaw and rpy given")
    if "rpy" in elem:
        if not allow_rpy:
            raise AuditError(f"{where}: rpy is not allowed here")
        return rot_rpy(*_numbers(f"{where}.rpy", elem["rpy"], (3,)))
    return rot_z(float(elem.get("yaw", 0.0)))


def _bbox_top(body: Body) -> float:
    return body.pose[2, 3] + body.shape.half_extents_world(body.pose[:3, :3])[2]


def load_scene(path: Path) -> Scene:
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise AuditError(f"{path}: {e}") from e
    if "robot" not in doc:
        raise AuditError(f"{path}: no top-level `robot`")
    robot_dir = (path.parent / doc["robot"]).resolve()

    static: list[Body] = []
    supports: dict[str, float] = {}  # support name -> top z

    def add_static(where: str, elem: dict, shape: Shape) -> Body:
        pos = _numbers(f"{where}.position", elem.get("position"), (3,))
        body = Body(elem["name"], shape, transform(_rotation(where, elem), pos))
        if elem.get("kind") == "table":
            supports[body.name] = _bbox_top(body)
        return body

    for b in doc.get("box", []):
        where = f"{path.name}: box '{b.get('name')}'"
        static.append(add_static(where, b, box(_numbers(f"{where}.size", b.get("size"), (3,)))))
    for c in doc.get("cylinder", []):
        where = f"{path.name}: cylinder '{c.get('name')}'"
        shape = Shape("cylinder", (float(c["radius"]), 0.5 * float(c["height"])))
        static.append(add_static(where, c, shape))
    # Cabinet parts are supports too and may carry trays, so read them before the trays; the
    # static list keeps SCENES.md's order (boxes, cylinders, trays, parts) for the report only.
    parts: list[Body] = []
    for cab in doc.get("cabinet", []):
        for part in cab.get("part", []):
            where = f"{path.name}: cabinet '{cab.get('name')}'.part '{part.get('name')}'"
            parts.append(add_static(where, part, box(_numbers(f"{where}.size", part["size"], (3,)))))
    for t in doc.get("tray", []):
        where = f"{path.name}: tray '{t.get('name')}'"
        size = _numbers(f"{where}.size", t.get("size"), (3,))
        pos = _numbers(f"{where}.position", t.get("position"), (2, 3) if "on" in t else (3,))
        if len(pos) == 2:
            if t["on"] not in supports:
                raise AuditError(f"{where}.on: '{t['on']}' is not a table or an earlier tray")
            pos.append(supports[t["on"]] + size[2] / 2)
        body = Body(t["name"], box(size), transform(_rotation(where, t, allow_rpy=False), pos))
        supports[body.name] = pos[2] + size[2] / 2
        static.append(body)
    static.extend(parts)

    drawers: list[Drawer] = []
    for cab in doc.get("cabinet", []):
        d = cab.get("drawer")
        if d is None:
            raise AuditError(f"{path.name}: cabinet '{cab.get('name')}' has no drawer")
        where = f"{path.name}: cabinet '{cab['name']}'.drawer '{d.get('name')}'"
        size = np.array(_numbers(f"{where}.size", d["size"], (3,)))
        axis = np.array(_numbers(f"{where}.open_direction", d["open_direction"], (3,)))
        if np.linalg.norm(axis) == 0:
            raise AuditError(f"{where}.open_direction: zero")
        axis = axis / np.linalg.norm(axis)
        sx, sy, sz = size
        w = DRAWER_WALL_M
        local = [
            Body(f"{d['name']}.bottom", box([sx, sy, w]), transform(None, [0, 0, -sz / 2 + w / 2])),
            Body(f"{d['name']}.wall+x", box([w, sy, sz - w]), transform(None, [sx / 2 - w / 2, 0, w / 2])),
            Body(f"{d['name']}.wall-x", box([w, sy, sz - w]), transform(None, [-sx / 2 + w / 2, 0, w / 2])),
            Body(f"{d['name']}.wall+y", box([sx - 2 * w, w, sz - w]), transform(None, [0, sy / 2 - w / 2, w / 2])),
            Body(f"{d['name']}.wall-y", box([sx - 2 * w, w, sz - w]), transform(None, [0, -sy / 2 + w / 2, w / 2])),
        ]
        knob = d.get("knob")
        if knob is None:
            raise AuditError(f"{where}: no knob")
        local.append(
            Body(
                knob["name"],
                box(_numbers(f"{where}.knob.size", knob["size"], (3,))),
                transform(None, _numbers(f"{where}.knob.offset", knob["offset"], (3,))),
            )
        )
        drawers.append(
            Drawer(
                cabinet=cab["name"],
                name=d["name"],
                knob=knob["name"],
                size=size,
                world_from_closed=transform(
                    _rotation(where, d), _numbers(f"{where}.position", d["position"], (3,))
                ),
                axis=axis,
                travel=float(d.get("travel", 0.0)),
                opening=float(d.get("opening", 0.0)),
                parts=local,
            )
        )

    sizes: dict[str, np.ndarray] = {}
    for o in doc.get("object", []):
        where = f"{path.name}: object '{o.get('name')}'"
        rpy = o.get("rpy")
        if rpy is not None and (abs(rpy[0]) > 1e-12 or abs(rpy[1]) > 1e-12):
            raise AuditError(f"{where}: roll/pitch are not supported (plan.json gives only yaw)")
        sizes[o["name"]] = np.array(_numbers(f"{where}.size", o.get("size"), (3,)))
    return Scene(path, doc.get("name", path.stem), robot_dir, static, drawers, sizes)


# --------------------------------------------------------------------------------------------
# Robot: robot.toml, URDF XML (joints, mimic, collision geometry), pybullet for kinematics
# --------------------------------------------------------------------------------------------


@dataclass
class UrdfJoint:
    name: str
    kind: str
    lower: float
    upper: float
    mimic: tuple[str, float, float] | None  # leader, multiplier, offset


@dataclass
class RobotModel:
    directory: Path
    urdf: Path
    ee_link: str
    fixed: dict[str, float]
    hand_links: list[str]
    joints: dict[str, UrdfJoint]
    collisions: dict[str, list[tuple[Shape, np.ndarray]]]  # link -> (shape, link from shape)


def _origin(elem) -> np.ndarray:
    o = elem.find("origin")
    xyz = [0.0, 0.0, 0.0] if o is None else [float(v) for v in o.get("xyz", "0 0 0").split()]
    rpy = [0.0, 0.0, 0.0] if o is None else [float(v) for v in o.get("rpy", "0 0 0").split()]
    return transform(rot_rpy(*rpy), xyz)


def load_robot(robot_dir: Path) -> RobotModel:
    toml_path = robot_dir / "robot.toml"
    try:
        doc = tomllib.loads(toml_path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise AuditError(f"{toml_path}: {e}") from e
    for key in ("urdf", "ee_link"):
        if key not in doc:
            raise AuditError(f"{toml_path}: no `{key}`")
    urdf = robot_dir / doc["urdf"]
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as e:
        raise AuditError(f"{urdf}: {e}") from e

    joints: dict[str, UrdfJoint] = {}
    for j in root.findall("joint"):
        lim = j.find("limit")
        lower = float(lim.get("lower", 0)) if lim is not None else 0.0
        upper = float(lim.get("upper", 0)) if lim is not None else 0.0
        if j.get("type") == "continuous":
            lower, upper = -math.inf, math.inf
        m = j.find("mimic")
        mimic = None
        if m is not None:
            mimic = (m.get("joint"), float(m.get("multiplier", 1)), float(m.get("offset", 0)))
        joints[j.get("name")] = UrdfJoint(j.get("name"), j.get("type"), lower, upper, mimic)

    collisions: dict[str, list[tuple[Shape, np.ndarray]]] = {}
    for link in root.findall("link"):
        items = []
        for c in link.findall("collision"):
            g = c.find("geometry")
            prim = None if g is None or len(g) == 0 else g[0]
            if prim is None:
                raise AuditError(f"{urdf}: link '{link.get('name')}' has an empty <geometry>")
            if prim.tag == "box":
                shape = box([float(v) for v in prim.get("size").split()])
            elif prim.tag == "cylinder":
                shape = Shape("cylinder", (float(prim.get("radius")), 0.5 * float(prim.get("length"))))
            elif prim.tag == "sphere":
                shape = Shape("sphere", (float(prim.get("radius")),))
            else:
                raise AuditError(
                    f"{urdf}: link '{link.get('name')}': <{prim.tag}> collision geometry is not "
                    "supported by this audit (box, cylinder, sphere only)"
                )
            items.append((shape, _origin(c)))
        collisions[link.get("name")] = items

    grasp = doc.get("grasp", {})
    model = RobotModel(
        directory=robot_dir,
        urdf=urdf,
        ee_link=doc["ee_link"],
        fixed={k: float(v) for k, v in doc.get("fixed", {}).items()},
        hand_links=list(grasp.get("hand_links", [])),
        joints=joints,
        collisions=collisions,
    )
    for name in [model.ee_link, *model.hand_links]:
        if name not in collisions:
            raise AuditError(f"{toml_path}: link '{name}' is not in {urdf.name}")
    for name in model.fixed:
        if name not in joints:
            raise AuditError(f"{toml_path}: [fixed] joint '{name}' is not in {urdf.name}")
    return model


# --------------------------------------------------------------------------------------------
# Plan
# --------------------------------------------------------------------------------------------


def load_plan(path: Path) -> dict:
    try:
        plan = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise AuditError(f"{path}: {e}") from e
    traj = plan.get("trajectory")
    if not traj or not traj.get("points"):
        raise AuditError(f"{path}: no trajectory points")
    names = traj["joint_names"]
    if names[:3] != ["base_x", "base_y", "base_yaw"]:
        raise AuditError(f"{path}: joint_names must start with base_x, base_y, base_yaw: {names[:3]}")
    if any(len(p) != len(names) for p in traj["points"]):
        raise AuditError(f"{path}: a trajectory point does not have {len(names)} values")
    return plan


def densify(
    points: np.ndarray, kinds: list[str], refine: int = 1
) -> list[tuple[int, float, np.ndarray]]:
    """States (segment index, fraction, q) with at most BASE_STEP_M of base travel,
    PRISMATIC_STEP_M of prismatic and REVOLUTE_STEP_RAD of revolute travel between neighbours,
    each divided by ``refine``. ``kinds`` gives each joint from index 3 on ("prismatic" or
    anything revolute-like)."""
    out = []
    scale = refine * np.array(
        [1.0 / (PRISMATIC_STEP_M if k == "prismatic" else REVOLUTE_STEP_RAD) for k in kinds]
    )
    for i in range(len(points) - 1):
        a, b = points[i], points[i + 1]
        d = b - a
        steps = max(
            refine * math.hypot(d[0], d[1]) / BASE_STEP_M,
            refine * abs(d[2]) / REVOLUTE_STEP_RAD,
            float(np.max(np.abs(d[3:]) * scale)) if len(kinds) else 0.0,
        )
        n = max(1, math.ceil(steps - 1e-9))
        for k in range(n):
            f = k / n
            out.append((i, f, a + f * d))
    out.append((len(points) - 1, 0.0, points[-1].copy()))
    return out


# --------------------------------------------------------------------------------------------
# The audit of one plan
# --------------------------------------------------------------------------------------------


@dataclass
class Worst:
    depth: float = 0.0  # metres, > 0 is penetration
    a: str = "-"
    b: str = "-"
    at: float = -1.0  # trajectory point (fractional)

    def offer(self, depth: float, a: str, b: str, at: float) -> None:
        if depth > self.depth:
            self.depth, self.a, self.b, self.at = depth, a, b, at

    def as_dict(self) -> dict:
        return {"depth_mm": self.depth * 1e3, "a": self.a, "b": self.b, "at_point": self.at}


@dataclass
class Nearest:
    """The closest approach (signed distance; negative is a penetration) within the window."""

    distance: float = math.inf
    a: str = "-"
    b: str = "-"
    at: float = -1.0

    def offer(self, distance: float, a: str, b: str, at: float) -> None:
        if distance < self.distance:
            self.distance, self.a, self.b, self.at = distance, a, b, at

    def as_dict(self) -> dict:
        mm = self.distance * 1e3 if math.isfinite(self.distance) else None
        return {"distance_mm": mm, "a": self.a, "b": self.b, "at_point": self.at}


@dataclass
class Item:
    """A collision body in the pybullet world with its current pose."""

    name: str
    shape: Shape
    body: int
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    lo: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hi: np.ndarray = field(default_factory=lambda: np.zeros(3))
    synced: bool = False  # pybullet pose matches self.pose

    def place(self, pose: np.ndarray) -> None:
        self.pose = pose
        half = self.shape.half_extents_world(pose[:3, :3]) + AABB_SLACK_M
        self.lo, self.hi = pose[:3, 3] - half, pose[:3, 3] + half
        self.synced = False

    def sync(self) -> None:
        if not self.synced:
            pb.resetBasePositionAndOrientation(
                self.body, self.pose[:3, 3].tolist(), quat_from_matrix(self.pose[:3, :3])
            )
            self.synced = True


def signed_distance(a: Item, b: Item) -> float:
    """Signed distance of a and b, metres (negative: penetration depth), or inf when they are
    further apart than CLEARANCE_WINDOW_M; bounding-box prefilter first."""
    if np.any(a.lo > b.hi) or np.any(b.lo > a.hi):
        return math.inf
    a.sync()
    b.sync()
    pts = pb.getClosestPoints(a.body, b.body, CLEARANCE_WINDOW_M)
    return min((p[8] for p in pts), default=math.inf)


def penetration(a: Item, b: Item) -> float:
    """Penetration depth of a and b, metres (0 when apart)."""
    return max(0.0, -signed_distance(a, b))


class Auditor:
    """Builds the pybullet world for one scene and robot (in the current connection) and audits
    plans of that scene."""

    def __init__(self, scene: Scene, robot: RobotModel):
        self.scene, self.model = scene, robot
        with quiet_c_output():
            pb.resetSimulation()
            self.robot = pb.loadURDF(
                str(robot.urdf), useFixedBase=True, flags=pb.URDF_USE_IMPLICIT_CYLINDER
            )
        # pybullet's link and joint indices
        self.root_link = pb.getBodyInfo(self.robot)[0].decode()
        self.link_index = {self.root_link: -1}
        self.joint_index: dict[str, int] = {}
        for j in range(pb.getNumJoints(self.robot)):
            info = pb.getJointInfo(self.robot, j)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
        if set(self.link_index) != set(robot.collisions):
            raise AuditError(f"{robot.urdf}: pybullet and the XML parse disagree on the links")
        self._cross_check_geometry()
        dyn = pb.getDynamicsInfo(self.robot, -1)
        self.base_com = transform_from_pose(dyn[3], dyn[4])  # root link frame -> base COM

        # robot proxies: every collision element of every non-hand link
        self.proxies: list[tuple[Item, int, np.ndarray]] = []  # item, link index, link from shape
        for link, items in robot.collisions.items():
            if link in robot.hand_links:
                continue
            for shape, local in items:
                self.proxies.append((Item(link, shape, shape.create()), self.link_index[link], local))
        self.proxy_links = sorted({li for _, li, _ in self.proxies if li >= 0})

        self.static = [Item(b.name, b.shape, b.shape.create()) for b in scene.static]
        for item, b in zip(self.static, scene.static):
            item.place(b.pose)
        self.drawer_items = {
            d.name: [Item(p.name, p.shape, p.shape.create()) for p in d.parts] for d in scene.drawers
        }
        self.object_items: dict[str, Item] = {}

    def _cross_check_geometry(self) -> None:
        codes = {"box": pb.GEOM_BOX, "cylinder": pb.GEOM_CYLINDER, "sphere": pb.GEOM_SPHERE}
        for link, items in self.model.collisions.items():
            data = pb.getCollisionShapeData(self.robot, self.link_index[link])
            mine = sorted(codes[s.kind] for s, _ in items)
            theirs = sorted(d[2] for d in data)
            if mine != theirs:
                raise AuditError(
                    f"{self.model.urdf.name}: link '{link}': pybullet loaded shapes {theirs}, "
                    f"the XML parse found {mine}"
                )

    # --- robot state -------------------------------------------------------------------------

    def set_robot(self, names: list[str], q: np.ndarray) -> None:
        """Base and joints from q; fixed, mimic and other joints were set in prepare_joints."""
        root = transform(rot_z(q[2]), [q[0], q[1], 0.0])
        com = root @ self.base_com
        pb.resetBasePositionAndOrientation(
            self.robot, com[:3, 3].tolist(), quat_from_matrix(com[:3, :3])
        )
        values = dict(zip(names[3:], q[3:]))
        for name, v in values.items():
            pb.resetJointState(self.robot, self.joint_index[name], float(v))
        for name, (leader, mult, off) in self.mimics:
            if leader in values:
                pb.resetJointState(self.robot, self.joint_index[name], mult * values[leader] + off)

    def prepare_joints(self, names: list[str]) -> list[str]:
        """Sets the joints the trajectory does not drive; returns the kinds of its joints."""
        kinds = []
        for name in names[3:]:
            j = self.model.joints.get(name)
            if j is None or name not in self.joint_index:
                raise AuditError(f"trajectory joint '{name}' is not in {self.model.urdf.name}")
            if j.kind not in ("revolute", "continuous", "prismatic"):
                raise AuditError(f"trajectory joint '{name}' is {j.kind}, not movable")
            kinds.append(j.kind)
        driven = set(names[3:])
        self.mimics = []
        for name, j in self.model.joints.items():
            if j.kind not in ("revolute", "continuous", "prismatic") or name in driven:
                continue
            if j.mimic is not None:
                leader = self.model.joints.get(j.mimic[0])
                if leader is None:
                    raise AuditError(f"{self.model.urdf.name}: '{name}' mimics unknown '{j.mimic[0]}'")
                self.mimics.append((name, j.mimic))
                # a mimic joint moves |multiplier| times its leader: densify for it too
                continue
            if name in self.model.fixed:
                v = self.model.fixed[name]
            else:
                v = min(max(0.0, j.lower), j.upper)
            pb.resetJointState(self.robot, self.joint_index[name], v)
        for name, (leader, mult, off) in self.mimics:
            if leader not in driven:  # leader held fixed: set the follower once
                lv = self.model.fixed.get(leader, 0.0)
                pb.resetJointState(self.robot, self.joint_index[name], mult * lv + off)
        return kinds

    def link_pose(self, link: str) -> np.ndarray:
        li = self.link_index[link]
        if li == -1:
            pos, orn = pb.getBasePositionAndOrientation(self.robot)
            return transform_from_pose(pos, orn) @ inverse(self.base_com)
        s = pb.getLinkState(self.robot, li, computeForwardKinematics=True)
        return transform_from_pose(s[4], s[5])

    def place_proxies(self) -> None:
        states = pb.getLinkStates(self.robot, self.proxy_links, computeForwardKinematics=True)
        frames = {li: transform_from_pose(s[4], s[5]) for li, s in zip(self.proxy_links, states)}
        if any(li == -1 for _, li, _ in self.proxies):
            frames[-1] = self.link_pose(self.root_link)
        for item, li, local in self.proxies:
            item.place(frames[li] @ local)

    # --- the audit -----------------------------------------------------------------------------

    def audit(self, plan: dict, refine: int = 1, certify: bool = True) -> dict:
        traj = plan["trajectory"]
        names = traj["joint_names"]
        points = np.asarray(traj["points"], dtype=float)
        kinds = self.prepare_joints(names)
        for name, (leader, mult, _) in self.mimics:
            if leader in names and abs(mult) > 1:  # follower travels further than the leader
                kinds[names.index(leader) - 3] = self.model.joints[name].kind
        states = densify(points, kinds, refine)
        n_points = len(points)

        # objects
        initial = {o["name"]: o for o in plan.get("initial_objects", [])}
        final = {o["name"]: o for o in plan.get("final_objects", [])}
        for name in initial:
            if name not in self.scene.object_sizes:
                raise AuditError(f"plan object '{name}' is not an [[object]] of the scenario")
            if name not in final:
                raise AuditError(f"plan object '{name}' is not in final_objects")
            if name not in self.object_items:
                shape = box(self.scene.object_sizes[name])
                self.object_items[name] = Item(name, shape, shape.create())
        objects = {n: self.object_items[n] for n in initial}

        def pose_of(o: dict) -> np.ndarray:
            p = _numbers(f"plan object '{o['name']}'.position", o["position"], (3,))
            return transform(rot_z(float(o.get("yaw", 0.0))), p)

        drawers = {d.name: d for d in self.scene.drawers}
        knob_of = {}
        for d in self.scene.drawers:
            knob_of[d.knob] = d.name
            knob_of[d.name] = d.name
        events = sorted(traj.get("events", []), key=lambda e: e["point"])
        for e in events:
            if e["kind"] not in ("grasp", "release"):
                raise AuditError(f"unknown event kind {e['kind']!r}")
            if e["object"] not in objects and e["object"] not in knob_of:
                raise AuditError(f"event object '{e['object']}' is neither an object nor a knob")
            if not 0 <= e["point"] < n_points:
                raise AuditError(f"event at point {e['point']} outside the trajectory")
        by_point: dict[int, list[dict]] = {}
        for e in events:
            by_point.setdefault(e["point"], []).append(e)
        last_release = {}
        for e in events:
            if e["kind"] == "release" and e["object"] in objects:
                last_release[e["object"]] = e["point"]

        # pre-pass: each drawer's pose after its last knob hold, for the in-drawer objects
        drawer_start = {n: d.pose_at(d.opening) for n, d in drawers.items()}
        drawer_final = dict(drawer_start)
        rel_tmp = {}
        for e in events:
            if e["object"] in knob_of:
                dn = knob_of[e["object"]]
                self.set_robot(names, points[e["point"]])
                ee = self.link_pose(self.model.ee_link)
                if e["kind"] == "grasp":
                    rel_tmp[dn] = inverse(ee) @ drawer_final[dn]
                elif dn in rel_tmp:
                    drawer_final[dn] = ee @ rel_tmp.pop(dn)

        def containing_drawer(world_pose: np.ndarray, poses: dict) -> str:
            for dn, d in drawers.items():
                local = inverse(poses[dn]) @ world_pose
                if np.all(np.abs(local[:3, 3]) <= d.size / 2 + 1e-6):
                    return dn
            raise AuditError("an in_drawer object does not lie inside any drawer")

        # Modes. Objects: ("fixed", pose) | ("held", ee_from_object) | ("drawer", name,
        # drawer_from_object). Drawers: ("fixed", pose) | ("held", ee_from_drawer). Modes change
        # only at trajectory points with events.
        obj_mode: dict[str, tuple] = {}
        for n, o in initial.items():
            pose = pose_of(o)
            if o.get("in_drawer"):
                dn = containing_drawer(pose, drawer_start)
                obj_mode[n] = ("drawer", dn, inverse(drawer_start[dn]) @ pose)
            else:
                obj_mode[n] = ("fixed", pose)
        drawer_mode = {n: ("fixed", drawer_start[n]) for n in drawers}
        proxies = [p for p, _, _ in self.proxies]
        all_items = proxies + self.static + [it for dn in drawers for it in self.drawer_items[dn]]
        all_items += list(objects.values())
        drawer_stats = {n: {"max_offaxis_mm": 0.0, "max_tilt_deg": 0.0} for n in drawers}
        drawer_pose = dict(drawer_start)

        def place_world(q: np.ndarray, om: dict, dm: dict) -> tuple[np.ndarray, list]:
            """Poses every item for configuration q under modes (om, dm); returns the end
            effector's pose and the checked groups [(group a, group b, check name)]."""
            self.set_robot(names, q)
            ee = self.link_pose(self.model.ee_link)
            for dn, d in drawers.items():
                m = dm[dn]
                drawer_pose[dn] = m[1] if m[0] == "fixed" else ee @ m[1]
                for item, part in zip(self.drawer_items[dn], d.parts):
                    item.place(drawer_pose[dn] @ part.pose)
                if m[0] == "held":
                    off = drawer_pose[dn][:3, 3] - d.world_from_closed[:3, 3]
                    lateral = off - float(off @ d.axis) * d.axis
                    st = drawer_stats[dn]
                    st["max_offaxis_mm"] = max(st["max_offaxis_mm"], 1e3 * float(np.linalg.norm(lateral)))
                    tilt = rotation_angle(drawer_pose[dn][:3, :3] @ d.world_from_closed[:3, :3].T)
                    st["max_tilt_deg"] = max(st["max_tilt_deg"], math.degrees(tilt))
            held, free, riding = [], [], {dn: [] for dn in drawers}
            for n, item in objects.items():
                m = om[n]
                if m[0] == "fixed":
                    item.place(m[1])
                    free.append(item)
                elif m[0] == "held":
                    item.place(ee @ m[1])
                    held.append(item)
                else:
                    item.place(drawer_pose[m[1]] @ m[2])
                    free.append(item)
                    riding[m[1]].append(item)
            self.place_proxies()
            world = self.static + [it for dn in drawers for it in self.drawer_items[dn]] + free
            groups = [
                (proxies, world, "robot"),  # non-hand links against everything not held
                (held, world + proxies, "carried"),  # held objects: world, objects, robot
            ]
            for dn in drawers:  # a held drawer with its riding objects: static world, others
                if dm[dn][0] == "held":
                    others = self.static + [it for it in free if it not in riding[dn]]
                    groups.append((self.drawer_items[dn] + riding[dn], others, "carried"))
            return ee, groups

        def settle(n: str, released: np.ndarray) -> np.ndarray:
            """Where object n, let go of at `released` before its last release, comes to rest:
            levelled at its yaw and lowered straight down until it touches what is under it (at
            most 0.3 m); as released when it already touches something or nothing is below."""
            yaw = math.atan2(released[1, 0], released[0, 0])
            level = transform(rot_z(yaw), released[:3, 3])
            item = objects[n]
            others = list(self.static) + [it for its in self.drawer_items.values() for it in its]
            others += [objects[m] for m in objects if m != n]

            def clear(dz: float) -> bool:
                pose = level.copy()
                pose[2, 3] -= dz
                item.place(pose)
                return all(signed_distance(item, o) >= 0.0 for o in others)

            if not clear(0.0) or clear(0.3):
                item.place(released)
                return released
            lo, hi = 0.0, 0.3
            for _ in range(24):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if clear(mid) else (lo, mid)
            pose = level.copy()
            pose[2, 3] -= lo
            item.place(pose)
            return pose

        def near_pairs(groups: list, lo: np.ndarray | None = None, hi: np.ndarray | None = None):
            """(a, b, check) whose bounding boxes overlap: the current ones, or the boxes given
            per item index in all_items (lo, hi) when provided."""
            out = []
            for ga, gb, check in groups:
                if not ga or not gb:
                    continue
                if lo is None:
                    lo_a = np.array([it.lo for it in ga]); hi_a = np.array([it.hi for it in ga])
                    lo_b = np.array([it.lo for it in gb]); hi_b = np.array([it.hi for it in gb])
                else:
                    ia = [index[id(it)] for it in ga]; ib = [index[id(it)] for it in gb]
                    lo_a, hi_a, lo_b, hi_b = lo[ia], hi[ia], lo[ib], hi[ib]
                near = np.all((lo_a[:, None, :] <= hi_b[None]) & (lo_b[None] <= hi_a[:, None, :]), axis=2)
                out.extend((ga[i], gb[j], check) for i, j in zip(*np.nonzero(near)))
            return out

        index = {id(it): k for k, it in enumerate(all_items)}
        worst = {"robot": Worst(), "carried": Worst()}
        nearest = {"robot": Nearest(), "carried": Nearest()}
        pairs = {"robot": {}, "carried": {}}
        counters = {"certify_states": 0, "certify_capped": 0}
        pair_min: dict[tuple[int, int], float] = {}  # smallest signed distance seen per pair

        def measure(cands: list, at: float) -> dict:
            """Signed distances of the candidate pairs (finite ones only), recorded."""
            out = {}
            for a, b, check in cands:
                d = signed_distance(a, b)
                if not math.isfinite(d):
                    continue
                key = (id(a), id(b))
                out[key] = d
                pair_min[key] = min(pair_min.get(key, math.inf), d)
                nearest[check].offer(d, a.name, b.name, at)
                if d < 0.0:
                    key = f"{a.name} | {b.name}"
                    pairs[check][key] = max(pairs[check].get(key, 0.0), -d * 1e3)
                    worst[check].offer(-d, a.name, b.name, at)
            return out

        def snapshot() -> tuple:
            return (
                np.array([it.lo for it in all_items]),
                np.array([it.hi for it in all_items]),
                [it.pose for it in all_items],
            )

        def certify_interval(s0: tuple, s1: tuple, om: dict, dm: dict, groups: list) -> None:
            """Bisects (s0, s1) until no pair can hide a penetration more than CERTIFY_TOL_M
            deeper than the deepest one seen for that pair (or than 0 when none was): over an
            interval, distance >= (d0 + d1 - D) / 2 with D a bound on how far any point of the
            two shapes travels (Shape.max_displacement)."""
            (q0, t0, d0, (lo0, hi0, P0)), (q1, t1, d1, (lo1, hi1, P1)) = s0, s1
            cands = near_pairs(groups, np.minimum(lo0, lo1), np.maximum(hi0, hi1))
            todo = []
            for a, b, check in cands:
                key = (id(a), id(b))
                todo.append((a, b, check, min(d0.get(key, CLEARANCE_WINDOW_M), CLEARANCE_WINDOW_M),
                             min(d1.get(key, CLEARANCE_WINDOW_M), CLEARANCE_WINDOW_M)))
            stack = [(q0, t0, P0, q1, t1, P1, todo, 0)]
            budget = CERTIFY_MAX_STATES
            while stack:
                qa, ta, Pa, qb, tb, Pb, todo, level = stack.pop()
                open_ = []
                for a, b, check, da, db in todo:
                    ka, kb = index[id(a)], index[id(b)]
                    motion = a.shape.max_displacement(Pa[ka], Pb[ka]) + b.shape.max_displacement(Pa[kb], Pb[kb])
                    floor = min(pair_min.get((id(a), id(b)), 0.0), 0.0) - CERTIFY_TOL_M
                    if (da + db - motion) / 2 < floor:
                        open_.append((a, b, check, da, db))
                if not open_:
                    continue
                if level >= CERTIFY_MAX_LEVEL or budget <= 0:
                    counters["certify_capped"] += 1
                    continue
                budget -= 1
                counters["certify_states"] += 1
                qm, tm = 0.5 * (qa + qb), 0.5 * (ta + tb)
                place_world(qm, om, dm)
                dmid = measure([(a, b, c) for a, b, c, _, _ in open_], tm)
                Pm = [it.pose for it in all_items]
                mids = [min(dmid.get((id(a), id(b)), CLEARANCE_WINDOW_M), CLEARANCE_WINDOW_M) for a, b, _, _, _ in open_]
                stack.append((qa, ta, Pa, qm, tm, Pm, [(a, b, c, da, m) for (a, b, c, da, _), m in zip(open_, mids)], level + 1))
                stack.append((qm, tm, Pm, qb, tb, Pb, [(a, b, c, m, db) for (a, b, c, _, db), m in zip(open_, mids)], level + 1))

        placements = []
        prev = None  # (q, at, distances, snapshot, events at that point?)
        for seg, frac, q in states:
            at = seg + frac
            evs = by_point.get(seg, []) if frac == 0.0 else []
            om_interval, dm_interval = dict(obj_mode), dict(drawer_mode)  # modes on (prev, here)
            ee, groups = place_world(q, obj_mode, drawer_mode)
            grasps = [e for e in evs if e["kind"] == "grasp"]
            for e in grasps:  # the relative pose is frozen here
                if e["object"] in knob_of:
                    dn = knob_of[e["object"]]
                    drawer_mode[dn] = ("held", inverse(ee) @ drawer_pose[dn])
                else:
                    obj_mode[e["object"]] = ("held", inverse(ee) @ objects[e["object"]].pose)
            if grasps:
                ee, groups = place_world(q, obj_mode, drawer_mode)
            dist = measure(near_pairs(groups), at)
            snap = snapshot()

            if certify and prev is not None:
                placed = counters["certify_states"]
                if prev[4] or evs:  # modes differ at an end: re-measure both ends under the interval's
                    e0 = self._ends(place_world, measure, near_pairs, snapshot, prev[0], prev[1], om_interval, dm_interval)
                    e1 = self._ends(place_world, measure, near_pairs, snapshot, q, at, om_interval, dm_interval)
                    _, g_int = place_world(q, om_interval, dm_interval)
                    certify_interval(e0, e1, om_interval, dm_interval, g_int)
                else:
                    certify_interval(prev[:4], (q, at, dist, snap), om_interval, dm_interval, groups)
                if prev[4] or evs or counters["certify_states"] != placed:
                    ee, groups = place_world(q, obj_mode, drawer_mode)  # back to this state

            for e in evs:
                if e["kind"] != "release":
                    continue
                if e["object"] in knob_of:
                    dn = knob_of[e["object"]]
                    drawer_mode[dn] = ("fixed", drawer_pose[dn].copy())
                    continue
                n = e["object"]
                released = objects[n].pose
                if last_release.get(n) == seg:
                    rest = pose_of(final[n])
                    if final[n].get("in_drawer"):
                        dn = containing_drawer(rest, drawer_final)
                        rel = inverse(drawer_final[dn]) @ rest
                        obj_mode[n] = ("drawer", dn, rel)
                        rest = drawer_pose[dn] @ rel
                    else:
                        obj_mode[n] = ("fixed", rest)
                    d = released[:3, 3] - rest[:3, 3]
                    placements.append(
                        {
                            "object": n,
                            "point": seg,
                            "dxy_mm": 1e3 * math.hypot(d[0], d[1]),
                            "dz_mm": 1e3 * d[2],
                            "dangle_deg": math.degrees(rotation_angle(released[:3, :3] @ rest[:3, :3].T)),
                        }
                    )
                else:
                    obj_mode[n] = ("fixed", settle(n, released))
            prev = (q, at, dist, snap, bool(evs))

        out_drawers = {}
        for dn, d in drawers.items():
            off = drawer_pose[dn][:3, 3] - d.world_from_closed[:3, 3]
            out_drawers[dn] = {**drawer_stats[dn], "final_opening_m": float(off @ d.axis), "travel_m": d.travel}
        return {
            "n_points": n_points,
            "n_states": len(states),
            "certified": certify,
            "certify_states": counters["certify_states"],
            "certify_capped": counters["certify_capped"],
            "robot": worst["robot"].as_dict(),
            "carried": worst["carried"].as_dict(),
            "robot_nearest": nearest["robot"].as_dict(),
            "carried_nearest": nearest["carried"].as_dict(),
            "robot_pairs_mm": pairs["robot"],
            "carried_pairs_mm": pairs["carried"],
            "placements": placements,
            "drawers": out_drawers,
        }

    @staticmethod
    def _ends(place_world, measure, near_pairs, snapshot, q, at, om, dm) -> tuple:
        """A state measured under given modes: (q, at, distances, snapshot)."""
        _, groups = place_world(q, om, dm)
        return (q, at, measure(near_pairs(groups), at), snapshot())


# --------------------------------------------------------------------------------------------
# Workers: plan (the lgp binary) and audit
# --------------------------------------------------------------------------------------------

_CACHE: dict = {}


def _connect() -> None:
    if pb is None:
        raise AuditError("pybullet is not installed (python3 -m pip install pybullet==3.2.7)")
    if "client" not in _CACHE:
        with quiet_c_output():
            _CACHE["client"] = pb.connect(pb.DIRECT)


def audit_file(plan_path: Path, scenario_path: Path, refine: int = 1, certify: bool = True) -> dict:
    """Audits one plan.json against one scenario file in this process's pybullet world."""
    _connect()
    plan = load_plan(plan_path)
    scene = load_scene(scenario_path)
    robot = load_robot(scene.robot_dir)
    t0 = time.perf_counter()
    result = Auditor(scene, robot).audit(plan, refine, certify)
    result["audit_s"] = time.perf_counter() - t0
    return result


def run_task(task: dict) -> dict:
    """Plans (unless reused) and audits one (scenario, seed); never raises."""
    out = {"scenario": task["scenario"], "seed": task["seed"], "status": None, "error": None}
    plan_dir = Path(task["plan_dir"])
    plan_path = plan_dir / "plan.json"
    try:
        if not (task["reuse"] and plan_path.exists()):
            plan_dir.mkdir(parents=True, exist_ok=True)
            cmd = [
                task["lgp"], "plan", str(task["scenario_path"]), "--seed", str(task["seed"]),
                "--mode", "rlgp", "--out", str(plan_dir),
            ]
            if task["plan_timeout"]:
                cmd += ["--timeout", str(task["plan_timeout"])]
            t0 = time.perf_counter()
            with open(plan_dir / "plan.log", "w") as log:
                try:
                    proc = subprocess.run(
                        cmd, cwd=task["repo"], stdout=log, stderr=subprocess.STDOUT,
                        timeout=(task["plan_timeout"] or 3600) + 120,
                    )
                except subprocess.TimeoutExpired:
                    out["status"] = "killed (planner overran --plan-timeout)"
                    return out
            out["plan_s"] = time.perf_counter() - t0
            if not plan_path.exists():
                out["status"] = f"no plan.json (planner exit {proc.returncode}, see {plan_dir / 'plan.log'})"
                return out
        plan = json.loads(plan_path.read_text())
        out["status"] = plan.get("status")
        if out["status"] != "solved":
            return out
        out.update(audit_file(plan_path, Path(task["scenario_path"]), task["refine"], task["certify"]))
    except AuditError as e:
        out["error"] = str(e)
    except Exception as e:  # noqa: BLE001 - a bug or an unexpected input: report, keep going
        out["error"] = f"{type(e).__name__}: {e}"
    return out


# --------------------------------------------------------------------------------------------
# Reporting
# --------------------------------------------------------------------------------------------


def _where(w: dict) -> str:
    if w["depth_mm"] <= 0:
        return "-"
    return f"{w['a']} / {w['b']} @ point {w['at_point']:.2f}"


def plan_line(r: dict, threshold_mm: float) -> str:
    head = f"{r['scenario']:<18} seed {r['seed']:>3}"
    if r.get("error"):
        return f"{head}  ERROR: {r['error']}"
    if r["status"] != "solved":
        return f"{head}  not audited: status {r['status']}"
    rb, cr = r["robot"], r["carried"]
    flag = " VIOLATION" if rb["depth_mm"] > threshold_mm or cr["depth_mm"] > threshold_mm else ""
    place = max((p["dxy_mm"] for p in r["placements"]), default=0.0)
    near = r["robot_nearest"]
    clear = "> 20" if near["distance_mm"] is None else f"{near['distance_mm']:.2f}"
    return (
        f"{head}  {r['n_states']:>5} states  robot {rb['depth_mm']:6.2f} mm ({_where(rb)})"
        f"  carried {cr['depth_mm']:6.2f} mm ({_where(cr)})  robot nearest {clear} mm"
        f"  place dxy {place:.1f} mm{flag}"
    )


def summarise(results: list[dict], threshold_mm: float) -> str:
    lines = []
    by_scn: dict[str, list[dict]] = {}
    for r in results:
        by_scn.setdefault(r["scenario"], []).append(r)
    hdr = (
        f"{'scenario':<18} {'plans':>5} {'solved':>6} {'audited':>7} {'robot>thr':>9} "
        f"{'worst robot mm':>14}  {'carried>thr':>11} {'worst carried mm':>16}  "
        f"{'place dxy max':>13} {'nearest mm':>10} {'audit s':>8}"
    )
    lines += [hdr, "-" * len(hdr)]
    for scn, rs in by_scn.items():
        solved = [r for r in rs if r["status"] == "solved"]
        audited = [r for r in solved if not r.get("error")]
        rv = [r for r in audited if r["robot"]["depth_mm"] > threshold_mm]
        cv = [r for r in audited if r["carried"]["depth_mm"] > threshold_mm]
        wr = max(audited, key=lambda r: r["robot"]["depth_mm"], default=None)
        wc = max(audited, key=lambda r: r["carried"]["depth_mm"], default=None)
        place = max((p["dxy_mm"] for r in audited for p in r["placements"]), default=0.0)
        nears = [r["robot_nearest"]["distance_mm"] for r in audited if r["robot_nearest"]["distance_mm"] is not None]
        near = f"{min(nears):.2f}" if nears else "> 20"
        t = sum(r.get("audit_s", 0.0) for r in audited)
        lines.append(
            f"{scn:<18} {len(rs):>5} {len(solved):>6} {len(audited):>7} {len(rv):>9} "
            f"{(wr['robot']['depth_mm'] if wr else 0):>14.3f}  {len(cv):>11} "
            f"{(wc['carried']['depth_mm'] if wc else 0):>16.3f}  {place:>13.1f} {near:>10} {t:>8.1f}"
        )
    lines.append(
        "(robot>thr / carried>thr: plans deeper than the threshold; nearest: the robot's smallest "
        "signed distance to the world over all audited plans, negative = penetration)"
    )
    lines.append("")
    lines.append("Worst cases and link/body pairs with any penetration (plans, deepest mm):")
    for scn, rs in by_scn.items():
        audited = [r for r in rs if r["status"] == "solved" and not r.get("error")]
        for key, label in (("robot", "robot"), ("carried", "carried")):
            w = max(audited, key=lambda r: r[key]["depth_mm"], default=None)
            if w and w[key]["depth_mm"] > 0:
                lines.append(f"  {scn} {label}: worst {w[key]['depth_mm']:.3f} mm, seed {w['seed']}, {_where(w[key])}")
            pairs: dict[str, list[float]] = {}
            for r in audited:
                for k, v in r[f"{key}_pairs_mm"].items():
                    pairs.setdefault(k, []).append(v)
            for k, v in sorted(pairs.items(), key=lambda kv: -max(kv[1]))[:8]:
                lines.append(f"      {label:<7} {k:<48} {len(v):>3} plans  max {max(v):7.3f} mm")
        drawers = [(r["seed"], dn, d) for r in audited for dn, d in r.get("drawers", {}).items()]
        if drawers:
            off = max(d["max_offaxis_mm"] for _, _, d in drawers)
            tilt = max(d["max_tilt_deg"] for _, _, d in drawers)
            fo = [d["final_opening_m"] for _, _, d in drawers]
            lines.append(
                f"  {scn} drawer while held: off-axis up to {off:.1f} mm, tilt up to {tilt:.2f} deg;"
                f" final opening {min(fo) * 1e3:.1f} .. {max(fo) * 1e3:.1f} mm"
            )
        errs = [r for r in rs if r.get("error")]
        for r in errs:
            lines.append(f"  {scn} seed {r['seed']}: ERROR {r['error']}")
        unsolved: dict[str, int] = {}
        for r in rs:
            if r["status"] != "solved":
                unsolved[str(r["status"])] = unsolved.get(str(r["status"]), 0) + 1
        if unsolved:
            lines.append(f"  {scn} not audited: {unsolved}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Self-test of the collision engine
# --------------------------------------------------------------------------------------------


def self_test() -> int:
    """Known penetrations: face, edge-first and corner-first boxes, a lying cylinder and a
    sphere pressed 0.4 / 0.6 / 2 mm into a box; apart by 0.4 mm must read 0."""
    _connect()
    pb.resetSimulation()
    table = Item("table", box([0.6, 1.4, 0.1]), box([0.6, 1.4, 0.1]).create())
    table.place(np.eye(4))
    cube = box([0.1, 0.1, 0.1])
    v = np.array([1.0, 1.0, 1.0]) / math.sqrt(3)  # rotate the (1,1,1) corner to -z
    axis = np.cross(v, [0, 0, -1.0])
    ang = math.atan2(np.linalg.norm(axis), v @ [0, 0, -1.0])
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    corner_rot = np.eye(3) + math.sin(ang) * k + (1 - math.cos(ang)) * k @ k
    cases = [
        ("face", cube, np.eye(3), 0.05),
        ("edge", cube, rot_x(math.pi / 4), 0.05 * math.sqrt(2)),
        ("corner", cube, corner_rot, 0.05 * math.sqrt(3)),
        ("cylinder side", Shape("cylinder", (0.03, 0.1)), rot_x(math.pi / 2), 0.03),
        ("sphere", Shape("sphere", (0.08,)), np.eye(3), 0.08),
    ]
    bad = 0
    for label, shape, rot, reach in cases:
        item = Item(label, shape, shape.create())
        for depth in (0.0004, 0.0006, 0.002, -0.0004):
            item.place(transform(rot, [0.1, 0.1, 0.05 + reach - depth]))
            got = penetration(item, table)
            ok = abs(got - max(depth, 0.0)) < 1e-6
            bad += not ok
            print(f"  {label:<14} set {depth * 1e3:+.2f} mm  measured {got * 1e3:.4f} mm  {'ok' if ok else 'WRONG'}")
    print("self-test", "passed" if bad == 0 else f"FAILED ({bad} cases)")
    return 0 if bad == 0 else 1


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def parse_seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-", 1)
            seeds.extend(range(int(a), int(b) + 1))
        elif part:
            seeds.append(int(part))
    if not seeds:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return seeds


def scenario_path(name: str) -> Path:
    p = Path(name)
    if p.suffix == ".toml":
        return p.resolve()
    return REPO / "scenarios" / f"{name}.toml"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=[], help="scenario names (scenarios/<name>.toml) or .toml paths")
    ap.add_argument("--seeds", type=parse_seeds, default=[1], help="e.g. 1-100 or 1,3,5-9")
    ap.add_argument("--out", type=Path, default=Path("/tmp/audit"), help="plans and results go here")
    ap.add_argument("--reuse", action="store_true", help="do not re-plan when OUT/plans/<scn>/seed_<N>/plan.json exists")
    ap.add_argument("--workers", type=int, default=2, help="parallel workers (at most 2)")
    ap.add_argument("--lgp", type=Path, default=REPO / "target" / "release" / "lgp", help="the planner binary")
    ap.add_argument("--plan-timeout", type=float, default=300.0, help="planner --timeout, seconds (0: none)")
    ap.add_argument("--refine", type=int, default=1, metavar="N",
                    help="divide the densification steps (1 cm, 1 cm, 1 deg) by N to measure the sampling error")
    ap.add_argument("--no-certify", action="store_true",
                    help="check the densified states only (no bisection between them)")
    ap.add_argument("--results-name", default="audit_results.json", help="results file name under --out")
    ap.add_argument("--threshold-mm", type=float, default=THRESHOLD_M * 1e3, help="violation depth (0.5)")
    ap.add_argument("--plan-json", type=Path, nargs="+", help="audit these plan.json files instead of planning")
    ap.add_argument("--scenario-file", type=Path, help="with --plan-json: the scenario (default: from the plan's `scenario`)")
    ap.add_argument("--self-test", action="store_true", help="check the collision engine on known penetrations")
    args = ap.parse_args(argv)

    if pb is None:
        print("error: pybullet is not installed (python3 -m pip install pybullet==3.2.7)", file=sys.stderr)
        return 2
    if args.self_test:
        return self_test()

    if args.plan_json:
        worst = 0.0
        for path in args.plan_json:
            try:
                plan = load_plan(path)
                scn = args.scenario_file or scenario_path(plan.get("scenario", ""))
                r = {"scenario": plan.get("scenario", "?"), "seed": plan.get("seed", -1), "status": plan.get("status"), "error": None}
                if r["status"] == "solved":
                    r.update(audit_file(path, scn, args.refine, not args.no_certify))
            except AuditError as e:
                print(f"{path}: error: {e}", file=sys.stderr)
                return 2
            print(plan_line(r, args.threshold_mm))
            for k in ("robot_pairs_mm", "carried_pairs_mm"):
                for pair, mm in sorted(r.get(k, {}).items(), key=lambda kv: -kv[1])[:10]:
                    print(f"    {k[:-9]:<7} {pair:<48} {mm:8.3f} mm")
            worst = max(worst, r.get("robot", {}).get("depth_mm", 0.0), r.get("carried", {}).get("depth_mm", 0.0))
        return 1 if worst > args.threshold_mm else 0

    if not args.scenarios:
        ap.error("give --scenarios (or --plan-json, or --self-test)")
    if not args.lgp.exists():
        ap.error(f"planner binary not found: {args.lgp}")
    workers = max(1, min(2, args.workers))
    tasks = []
    for name in args.scenarios:
        sp = scenario_path(name)
        if not sp.exists():
            ap.error(f"scenario not found: {sp}")
        for seed in args.seeds:
            tasks.append(
                {
                    "scenario": sp.stem, "seed": seed, "scenario_path": str(sp), "repo": str(REPO),
                    "lgp": str(args.lgp.resolve()), "reuse": args.reuse,
                    "plan_dir": str(args.out.resolve() / "plans" / sp.stem / f"seed_{seed}"),
                    "plan_timeout": args.plan_timeout, "refine": args.refine, "certify": not args.no_certify,
                }
            )
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = []
    if args.refine < 1:
        ap.error("--refine must be >= 1")
    print(
        f"{len(tasks)} plans, {workers} workers, threshold {args.threshold_mm} mm, "
        f"steps / {args.refine}, {'densified states only' if args.no_certify else 'certified between states'}, "
        f"out {args.out}", flush=True,
    )
    with multiprocessing.Pool(workers) as pool:
        for i, r in enumerate(pool.imap_unordered(run_task, tasks), 1):
            results.append(r)
            print(f"[{i:>4}/{len(tasks)} {time.perf_counter() - t0:7.1f}s] {plan_line(r, args.threshold_mm)}", flush=True)
    order = {n: i for i, n in enumerate(Path(s).stem for s in args.scenarios)}
    results.sort(key=lambda r: (order.get(r["scenario"], 0), r["seed"]))
    wall = time.perf_counter() - t0
    (args.out / args.results_name).write_text(
        json.dumps({"threshold_mm": args.threshold_mm, "refine": args.refine, "certify": not args.no_certify,
                    "wall_s": wall, "results": results}, indent=1)
    )
    print()
    print(summarise(results, args.threshold_mm))
    print(f"\nwall time {wall:.1f} s; results in {args.out / args.results_name}")
    violations = sum(
        1 for r in results if r["status"] == "solved" and not r.get("error")
        and max(r["robot"]["depth_mm"], r["carried"]["depth_mm"]) > args.threshold_mm
    )
    errors = sum(1 for r in results if r.get("error"))
    return 2 if errors else (1 if violations else 0)


if __name__ == "__main__":
    sys.exit(main())
