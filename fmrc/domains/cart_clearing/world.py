"""The pybullet world of cart clearing: the only module of fmrc that imports pybullet.

DIRECT mode (no GUI, no real-time simulation), fixed time step = the instance's period, one
pybullet client per World.  Each trial resets the simulation and reloads everything
(``reset``), so a trial never depends on the one before.

The rules leave the arm's dynamics a TODO (section 8.2); fmrc models an ideal position-servoed
arm: each step the joints move to the limited target kinematically (``set_joints``), so the
world is exact and reproducible, and pybullet serves for forward kinematics, the collision
geometry and (for controllers) inverse kinematics.  The cart top, the bins and the objects are
static bodies; the held object is carried by the tool rigidly.

Frames: the arm's base at the origin, z up.  A link's pose (``link_poses``) is pybullet's
link (inertial) frame, the frame its collision mesh vertices are given in; ``geometry`` turns
each mesh into its bounding box in that frame.  The mount (a disc) sits on the flange of the
last link, the tool (a thin cylinder) on the mount; the tool's tip is the suction point.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as pb
import pybullet_data

from ...msgs import ZERO_TIME, Time
from .geometry import cart_to_world, quat_to_matrix, static_boxes, world_to_cart, yaw_quat
from .instance import ProblemInstance
from .messages import ArmGeometry, LinkGeometry, Shape, pose_msg

TOOL_RADIUS = 0.015  # m, the suction tool's cylinder


@dataclass(frozen=True)
class ArmModel:
    urdf: str
    joints: tuple[int, ...]  # pybullet joint indices of the 7 arm joints
    flange: float  # m along z of the last joint's frame to the flange
    velocity: tuple[float, ...]  # rad/s: the enforced joint velocity limits
    home: tuple[float, ...]  # rad: the default initial pose
    fixed: dict[int, float]  # other joints (the Panda's fingers) held at these positions


# The iiwa URDF of pybullet_data gives 10 rad/s for every joint, a placeholder: these are KUKA's
# datasheet values for the LBR iiwa 7 R800 (98, 98, 100, 130, 140, 180, 180 deg/s).  The Panda's
# are its URDF's (Franka's datasheet).
ARM_MODELS = {
    "kuka_iiwa": ArmModel("kuka_iiwa/model.urdf", tuple(range(7)), 0.045,
                          tuple(np.radians([98, 98, 100, 130, 140, 180, 180]).round(4)),
                          (0.0, 0.5, 0.0, -1.4, 0.0, 1.25, 0.0), {}),
    "panda": ArmModel("franka_panda/panda.urdf", tuple(range(7)), 0.107,
                      (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
                      (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785), {9: 0.0, 10: 0.0}),
}


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """pybullet's C code prints URDF warnings on file descriptor 1: keep them off our stdout."""
    try:
        fd = os.dup(1)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            try:
                yield
            finally:
                os.dup2(fd, 1)
    finally:
        os.close(fd)


class World:
    """One pybullet client holding one trial's scene."""

    def __init__(self) -> None:
        self.client = pb.connect(pb.DIRECT)
        self.instance: ProblemInstance | None = None
        self.arm = -1
        self.model: ArmModel | None = None
        self.objects: dict[str, int] = {}  # object id -> body

    def close(self) -> None:
        if self.client >= 0:
            with contextlib.suppress(pb.error):
                pb.disconnect(self.client)
            self.client = -1

    def __del__(self) -> None:
        self.close()

    # -- scene ---------------------------------------------------------------------
    def reset(self, inst: ProblemInstance) -> None:
        """Reset the simulation and load the arm (at its home pose), the bins and no cart."""
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=inst.period, physicsClientId=c)
        pb.setRealTimeSimulation(0, physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        self.instance, self.model, self.objects = inst, ARM_MODELS[inst.arm.model], {}
        with quiet_stdout():
            self.arm = pb.loadURDF(self.model.urdf, useFixedBase=True, physicsClientId=c)
        for j, v in self.model.fixed.items():
            pb.resetJointState(self.arm, j, v, physicsClientId=c)
        self.set_joints(np.array(self.home()))
        for _, centre, size, orn in static_boxes(inst, cart_present=False):
            self._box(centre, size, orn)
        self.cart_body: int | None = None

    def home(self) -> list[float]:
        return list(self.instance.arm.home) if self.instance.arm.home is not None else list(self.model.home)

    def _box(self, centre, size, orn, mass: float = 0.0) -> int:
        c = self.client
        half = [float(s) / 2 for s in size]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        return pb.createMultiBody(mass, shape, -1, [float(v) for v in centre], orn, physicsClientId=c)

    def load_cart(self, objects: list) -> None:
        """Bring a cart and its objects (CartObject) to the station."""
        _, centre, size, orn = static_boxes(self.instance, cart_present=True)[0]
        self.cart_body = self._box(centre, size, orn)
        for o in objects:
            self.objects[o.id] = self._object_body(o)

    def _object_body(self, o) -> int:
        """A compound of one box per cell, in the cart frame (its base frame is the cart frame)."""
        c, s = self.client, self.instance.cart.cell_size
        n = len(o.cells)
        shape = pb.createCollisionShapeArray(
            [pb.GEOM_BOX] * n, halfExtents=[[s / 2, s / 2, o.height / 2]] * n,
            collisionFramePositions=[[(r + 0.5) * s, (col + 0.5) * s, o.height / 2] for r, col in o.cells],
            physicsClientId=c)
        return pb.createMultiBody(0.0, shape, -1, list(self.instance.cart.origin), yaw_quat(self.instance.cart.yaw),
                                  physicsClientId=c)

    def unload_cart(self) -> None:
        """The cart leaves with what is on it (a held object stays on the tool)."""
        if self.cart_body is not None:
            pb.removeBody(self.cart_body, physicsClientId=self.client)
            self.cart_body = None

    def remove_object(self, oid: str) -> None:
        body = self.objects.pop(oid, None)
        if body is not None:
            pb.removeBody(body, physicsClientId=self.client)

    def move_object(self, oid: str, pos: np.ndarray, orn: np.ndarray) -> None:
        pb.resetBasePositionAndOrientation(self.objects[oid], pos.tolist(), orn.tolist(), physicsClientId=self.client)

    def cart_to_world(self, p: np.ndarray) -> np.ndarray:
        return cart_to_world(self.instance.cart, p)

    def world_to_cart(self, p: np.ndarray) -> np.ndarray:
        return world_to_cart(self.instance.cart, p)

    # -- arm -----------------------------------------------------------------------
    def joint_names(self) -> list[str]:
        return [pb.getJointInfo(self.arm, j, physicsClientId=self.client)[1].decode() for j in self.model.joints]

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lower, upper) positions (rad) from the URDF and the enforced velocity limits (rad/s)."""
        infos = [pb.getJointInfo(self.arm, j, physicsClientId=self.client) for j in self.model.joints]
        lower = np.array([i[8] for i in infos])
        upper = np.array([i[9] for i in infos])
        return lower, upper, np.array(self.model.velocity) * self.instance.arm.velocity_scale

    def joint_positions(self) -> np.ndarray:
        return np.array([pb.getJointState(self.arm, j, physicsClientId=self.client)[0] for j in self.model.joints])

    def set_joints(self, q: np.ndarray) -> None:
        for j, v in zip(self.model.joints, q, strict=True):
            pb.resetJointState(self.arm, j, float(v), physicsClientId=self.client)

    def link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions (8, 3), quaternions xyzw (8, 4)) of the base and the 7 links' inertial frames."""
        c = self.client
        states = pb.getLinkStates(self.arm, list(self.model.joints), computeForwardKinematics=1, physicsClientId=c)
        base_p, base_q = pb.getBasePositionAndOrientation(self.arm, physicsClientId=c)
        pos = np.array([base_p] + [s[0] for s in states])
        orn = np.array([base_q] + [s[1] for s in states])
        return pos, orn

    def flange(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, quaternion) of the flange: the last joint's URDF frame moved along its z."""
        s = pb.getLinkState(self.arm, self.model.joints[-1], computeForwardKinematics=1, physicsClientId=self.client)
        q = np.array(s[5])
        return np.array(s[4]) + quat_to_matrix(q)[:, 2] * self.model.flange, q

    def end_effector(self) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
        """([(position, quaternion) of the mount's and the tool's frames (their centres)], the tool
        tip, the tool axis (unit, pointing from the flange to the tip))."""
        m = self.instance.mount
        fp, fq = self.flange()
        axis = quat_to_matrix(fq)[:, 2]
        mount = fp + axis * (m.thickness / 2)
        tool = fp + axis * (m.thickness + m.tool_length / 2)
        tip = fp + axis * (m.thickness + m.tool_length)
        return [(mount, fq), (tool, fq)], tip, axis

    def geometry(self) -> list[tuple[str, list[tuple[str, list[float], np.ndarray, np.ndarray]]]]:
        """[(link name, [(type, size, origin position, origin quaternion)])] in link_frames' order,
        then the mount and the tool: each arm link is the bounding box of its collision mesh."""
        c = self.client
        out = []
        for j in (-1, *self.model.joints):
            _, verts = pb.getMeshData(self.arm, j, physicsClientId=c)
            v = np.asarray(verts, dtype=float).reshape(-1, 3)
            lo, hi = v.min(axis=0), v.max(axis=0)
            name = (pb.getBodyInfo(self.arm, physicsClientId=c)[0].decode() if j < 0
                    else pb.getJointInfo(self.arm, j, physicsClientId=c)[12].decode())
            out.append((name, [("box", (hi - lo).tolist(), (hi + lo) / 2, np.array([0.0, 0, 0, 1]))]))
        m = self.instance.mount
        ident = np.array([0.0, 0, 0, 1])
        out.append(("mount", [("cylinder", [m.radius, m.thickness], np.zeros(3), ident)]))
        out.append(("tool", [("cylinder", [TOOL_RADIUS, m.tool_length], np.zeros(3), ident)]))
        return out

    def arm_geometry(self, stamp: Time = ZERO_TIME) -> ArmGeometry:
        """``geometry()`` as the message of the arm_geometry key."""
        links = [LinkGeometry(name, [Shape(kind, [float(v) for v in size], pose_msg(p, q)) for kind, size, p, q in shapes])
                 for name, shapes in self.geometry()]
        return ArmGeometry(stamp, self.instance.arm.model, links)

    def all_link_poses(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(position, quaternion) of every link of ``geometry()``, the mount and the tool included."""
        pos, orn = self.link_frames()
        return list(zip(pos, orn, strict=True)) + self.end_effector()[0]

    def ik(self, position: np.ndarray, down: bool = True, iterations: int = 200, tolerance: float = 1e-4,
           rest: np.ndarray | None = None, orientation=None) -> np.ndarray:
        """Joint positions putting the tool tip at `position` (pointing straight down when
        `down`, or with the flange at quaternion `orientation`), within the joint limits:
        pybullet's damped least squares, iterated from `rest` (default: the home pose turned
        toward the target) until the tip is within `tolerance` m (or `iterations` rounds).
        For controllers and tests; the runner never calls it."""
        c = self.client
        lower, upper, _ = self.joint_limits()
        m = self.instance.mount
        reach = m.thickness + m.tool_length + self.model.flange
        orn = orientation if orientation is not None else pb.getQuaternionFromEuler([np.pi, 0, 0]) if down else None
        saved = self.joint_positions()
        target = np.asarray(position, dtype=float)
        facing = np.array(self.home(), dtype=float)  # the home pose turned about the base toward the target
        facing[0] = np.clip(np.arctan2(target[1], target[0]), lower[0], upper[0])
        starts = [facing] if rest is None else [np.asarray(rest, dtype=float), facing]
        best, best_err = starts[0], np.inf
        try:
            for q in starts:  # from `rest`, then (a local minimum) from the facing home pose
                for _ in range(max(1, iterations // 10)):
                    self.set_joints(q)
                    # the last link's URDF frame is `reach` behind the tip along the tool axis
                    wrist = target - quat_to_matrix(orn)[:, 2] * reach if orn is not None else target
                    kw = dict(lowerLimits=lower.tolist(), upperLimits=upper.tolist(),
                              jointRanges=(upper - lower).tolist(), restPoses=q.tolist(),
                              maxNumIterations=10, residualThreshold=tolerance * 0.1, physicsClientId=c)
                    sol = pb.calculateInverseKinematics(self.arm, self.model.joints[-1], wrist.tolist(),
                                                        *([orn] if orn is not None else []), **kw)
                    q = np.clip(np.array(sol[: len(self.model.joints)]), lower, upper)
                    self.set_joints(q)
                    err = float(np.linalg.norm(self.end_effector()[1] - target))
                    if err < best_err:
                        best, best_err = q, err
                    if err < tolerance:
                        return q
            return best
        finally:
            self.set_joints(saved)


class ArmKinematics:
    """The arm of an instance for a controller (its own pybullet client, through this module):
    limits, inverse kinematics and forward kinematics in ArmGeometry's link order."""

    def __init__(self, instance: ProblemInstance) -> None:
        self.world = World()
        self.world.reset(instance.public() if not instance.hidden else instance)
        self.joint_names = self.world.joint_names()
        self.lower, self.upper, self.velocity = self.world.joint_limits()
        self.home = np.array(self.world.home())

    def close(self) -> None:
        self.world.close()

    def ik(self, position, orientation_xyzw=None, rest=None, tolerance: float = 1e-4,
           iterations: int = 200) -> list[float] | None:
        """Joint positions (within the limits) putting the tool tip at `position` with the flange
        at `orientation_xyzw` (None: pointing straight down), or None when the iteration does not
        bring the tip within `tolerance`."""
        q = self.world.ik(np.asarray(position, dtype=float), rest=None if rest is None else np.asarray(rest),
                          tolerance=tolerance, iterations=iterations, orientation=orientation_xyzw)
        tip = self.tool_tip(q)
        return q.tolist() if np.linalg.norm(tip - np.asarray(position)) <= tolerance else None

    def _at(self, q):
        saved = self.world.joint_positions()
        self.world.set_joints(np.asarray(q, dtype=float))
        return saved

    def link_poses(self, q) -> list[tuple[tuple, tuple]]:
        """((x, y, z), (qx, qy, qz, qw)) of every link at joint positions `q`, mount and tool last."""
        saved = self._at(q)
        try:
            return [(tuple(p.tolist()), tuple(o.tolist())) for p, o in self.world.all_link_poses()]
        finally:
            self.world.set_joints(saved)

    def tool_tip(self, q) -> np.ndarray:
        saved = self._at(q)
        try:
            return self.world.end_effector()[1]
        finally:
            self.world.set_joints(saved)

    def geometry(self, stamp: Time = ZERO_TIME) -> ArmGeometry:
        return self.world.arm_geometry(stamp)
