"""The robot in a recording's 3D view: the plant's bodies, the reference sleeve, the scale.

The geoms of the compiled MuJoCo model are drawn solid in their own frames under
``/robot/<body>/<geom>``; the reference robot (``/robot/reference``) is the same bodies,
each geom 1.5 mm larger and translucent, driven by the reference model's angles; an arc
with ticks every 0.1 rad of ``theta_l`` (``/robot/scale``) makes the link's swing readable.
:func:`robot_eye` frames all of it for the blueprint; :func:`body_poses` turns joint angles
into poses (see ``docs/recording.md``).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import rerun as rr

from ftc import FTCError
from ftc.io.recording_layout import GREY, path_part

#: Bodies drawn in the 3D view, with the entity they are drawn under.
ROBOT_BODIES = {"rotor": "/robot/rotor", "link": "/robot/link"}
#: The translucent reference robot: the same bodies driven by the reference model's angles.
REFERENCE_ROBOT = "/robot/reference"
#: The reference robot's geoms are drawn this much larger in every size [m] (a sleeve
#: around the plant's geoms: where the plant pokes out, it does not track).
REFERENCE_INFLATE = 0.0015
#: Colour of the reference robot (the reference's colour in the plots), translucent.
REFERENCE_RGBA = (230, 159, 0, 90)




def _xyzw(wxyz: np.ndarray) -> list[float]:
    w, x, y, z = (float(v) for v in wxyz)
    return [x, y, z, w]


def _rgba8(rgba: np.ndarray) -> list[int]:
    return [int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgba]


def _geom_archetype(
    m: mujoco.MjModel, g: int, inflate: float = 0.0, rgba: tuple[int, ...] | None = None
) -> Any | None:
    """The Rerun archetype drawing geom ``g`` in its own frame, solid (None if unsupported).

    ``inflate`` [m] is added to every radius and half-size (the reference robot's sleeve);
    ``rgba`` replaces the model's colour.
    """
    typ = mujoco.mjtGeom(int(m.geom_type[g]))
    size = np.asarray(m.geom_size[g], dtype=float) + inflate
    color = [list(rgba) if rgba is not None else _rgba8(m.geom_rgba[g])]
    solid = rr.components.FillMode.Solid
    if typ == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode=solid)
    if typ == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode=solid)
    if typ == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode=solid)
    if typ == mujoco.mjtGeom.mjGEOM_CYLINDER:  # MuJoCo and Rerun: centred, along +z
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color,
                              fill_mode=solid)  # fmt: skip
    if typ == mujoco.mjtGeom.mjGEOM_CAPSULE:  # Rerun's capsule starts at the origin
        half = size[1] - inflate  # the length of the segment stays; the radius grows
        return rr.Capsules3D(lengths=[2 * half], radii=[size[0]],
                             translations=[[0.0, 0.0, -half]], colors=color,
                             fill_mode=solid)  # fmt: skip
    return None


def _geom_name(m: mujoco.MjModel, g: int) -> str:
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
    return path_part(name) if name else f"geom_{g}"


def _robot_bodies(m: mujoco.MjModel) -> dict[int, str]:
    """Body id -> entity of the drawn bodies (the world body's geoms under ``/robot/base``)."""
    bodies = {0: "/robot/base"}
    for body, entity in ROBOT_BODIES.items():
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise FTCError(f"the MuJoCo model has no body named {body!r}")
        bodies[bid] = entity
    return bodies


def _log_geom(rec: rr.RecordingStream, m: mujoco.MjModel, g: int, path: str, arch: Any) -> None:
    rec.log(
        path,
        rr.Transform3D(
            translation=[float(v) for v in m.geom_pos[g]],
            quaternion=rr.Quaternion(xyzw=_xyzw(m.geom_quat[g])),
        ),
        static=True,
    )
    rec.log(path, arch, static=True)


def log_robot_static(rec: rr.RecordingStream, m: mujoco.MjModel, reference: bool) -> list[str]:
    """Static geometry of the world body, the robot bodies and (with ``reference``) the
    reference robot's translucent, inflated copies of them; returns skipped geoms."""
    rec.log("/robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    skipped = []
    for g in range(m.ngeom):
        parent = _robot_bodies(m).get(int(m.geom_bodyid[g]))
        if parent is None:
            continue
        arch = _geom_archetype(m, g)
        name = _geom_name(m, g)
        if arch is None:
            skipped.append(name)
            continue
        _log_geom(rec, m, g, f"{parent}/{name}", arch)
        if reference and parent != "/robot/base":
            ghost = _geom_archetype(m, g, REFERENCE_INFLATE, REFERENCE_RGBA)
            body = parent.removeprefix("/robot/")
            _log_geom(rec, m, g, f"{REFERENCE_ROBOT}/{body}/{name}", ghost)
    _log_angle_scale(rec, m)
    return skipped


def link_reach(m: mujoco.MjModel) -> float:
    """Distance [m] from the link's hinge to the farthest point of its geoms."""
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link")
    geoms = np.flatnonzero(m.geom_bodyid == bid)
    anchor = m.jnt_pos[m.body_jntadr[bid]]
    return float(max(np.linalg.norm(m.geom_pos[g] - anchor) + m.geom_rbound[g] for g in geoms))


#: The angle scale drawn behind the link's tip: its half-range and tick spacing [rad].
SCALE_RANGE, SCALE_TICK = 0.3, 0.1


def _log_angle_scale(rec: rr.RecordingStream, m: mujoco.MjModel) -> None:
    """``/robot/scale``: an arc just beyond the link's tip with ticks every 0.1 rad of
    ``theta_l`` (0 = hanging down), so that its +-0.15 rad swing reads off the 3D view.

    A rotation by ``theta`` about +y takes the hanging direction ``-z`` to
    ``(-sin theta, 0, -cos theta)``."""
    r = link_reach(m) + 0.003
    y = -0.006  # in front of the link (the eye looks along +y)
    phi = np.linspace(-SCALE_RANGE, SCALE_RANGE, 121)
    arc = np.stack([-r * np.sin(phi), np.full_like(phi, y), -r * np.cos(phi)], axis=1)
    ticks = np.arange(-SCALE_RANGE, SCALE_RANGE + 1e-9, SCALE_TICK)
    strips = [arc]
    for a in ticks:
        d = np.array([-np.sin(a), 0.0, -np.cos(a)])
        strips.append(np.stack([d * r + [0, y, 0], d * (r + 0.002) + [0, y, 0]]))
    rec.log(
        "/robot/scale",
        rr.LineStrips3D(strips, radii=0.0002, colors=[GREY]),
        static=True,
    )
    shown = ticks[[0, -1]]
    labels = [f"{a:+.1f} rad" for a in shown]
    pos = [[-(r + 0.005) * np.sin(a), y, -(r + 0.005) * np.cos(a)] for a in shown]
    rec.log(
        "/robot/scale/labels",
        rr.Points3D(pos, radii=0.0001, colors=[GREY], labels=labels, show_labels=True),
        static=True,
    )


def robot_eye(m: mujoco.MjModel) -> tuple[list[float], list[float]]:
    """Eye position and look target framing the robot and the angle scale.

    The rotor and the link at rest (``qpos0``: geom centres +- bounding radii) and the
    scale's arc with its labels fill a box (the base plate behind them is left out: it
    may be cut); the eye looks at the box's centre from the front (-y: the hinge axis
    points away from it), slightly from above and the side, far enough for the box to fit
    the view with a margin.
    """
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    moving = np.isin(m.geom_bodyid, [b for b in _robot_bodies(m) if b != 0])
    pos, rad = d.geom_xpos[moving], m.geom_rbound[moving][:, None]
    r = link_reach(m) + 0.008  # the scale's labels
    lo = np.minimum((pos - rad).min(axis=0), [-r, 0.0, -r])
    hi = np.maximum((pos + rad).max(axis=0), [r, 0.0, 0.0])
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(max(hi[0] - lo[0], hi[2] - lo[2]))
    eye = centre + half * np.array([0.35, -2.0, 0.35])
    return [float(v) for v in eye], [float(v) for v in centre]


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (..., 4) in (w, x, y, z) order."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors (..., 3) by unit quaternions (..., 4) (w, x, y, z)."""
    qv = np.concatenate([np.zeros((*v.shape[:-1], 1)), v], axis=-1)
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return _quat_mul(_quat_mul(q, qv), conj)[..., 1:]


def body_poses(m: mujoco.MjModel, body: str, angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a one-hinge body relative to its parent for joint angles ``angle`` (T,).

    Returns translations (T, 3) and quaternions (T, 4) in Rerun's (x, y, z, w) order:
    ``body_pos + body_quat * (a - R(axis, angle) a)`` and ``body_quat * q(axis, angle)``
    with the hinge anchor ``a`` and axis from the compiled model.
    """
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    if bid < 0:
        raise FTCError(f"the MuJoCo model has no body named {body!r}")
    if m.body_jntnum[bid] != 1 or m.jnt_type[m.body_jntadr[bid]] != mujoco.mjtJoint.mjJNT_HINGE:
        raise FTCError(f"body {body!r} must have exactly one hinge joint to be drawn")
    j = int(m.body_jntadr[bid])
    axis = np.asarray(m.jnt_axis[j], dtype=float)
    anchor = np.asarray(m.jnt_pos[j], dtype=float)
    half = 0.5 * np.asarray(angle, dtype=float)
    q = np.empty((half.size, 4))  # (x, y, z, w)
    s_half = np.sin(half)
    q[:, 0], q[:, 1], q[:, 2] = (s_half * axis[i] for i in range(3))
    q[:, 3] = np.cos(half)
    q0 = np.asarray(m.body_quat[bid], dtype=float)
    pos = np.asarray(m.body_pos[bid], dtype=float)
    if not anchor.any() and np.array_equal(q0, [1.0, 0.0, 0.0, 0.0]):
        return np.broadcast_to(pos, (half.size, 3)), q  # the common case, no products
    qj = q[:, [3, 0, 1, 2]]
    qb = np.broadcast_to(q0, qj.shape)
    tr = pos + _rotate(qb, anchor - _rotate(qj, np.broadcast_to(anchor, (half.size, 3))))
    q = _quat_mul(qb, qj)
    return tr, q[:, [1, 2, 3, 0]]


def joint_column(m: mujoco.MjModel, body: str) -> str:
    """Name of the (single) joint of a body: the trajectory column that drives it."""
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.body_jntadr[bid]))
    if not name:
        raise FTCError(f"the joint of body {body!r} has no name")
    return name
