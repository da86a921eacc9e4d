"""The render-only scene: the physics MJCF dressed for the camera, posed from a trajectory.

The physics model (:func:`models.mjcf.build_spec`) holds no visuals at all; this
module adds every one onto its own copy of the spec (it only adds elements,
it deletes nothing), into a model that only draws:

* materials, textures, a skybox, the visual settings (offscreen buffer sized
  for the video, shadows, fog, headlight) and a ``visual`` geom class;
* a tyre and rim on a child body of each wheel with a hinge ``spin_<C>``,
  set from the distance travelled over the wheel radius, with spokes so the
  turning shows, and a strut from the wheel up to the chassis;
* the chassis gets a car body (wheel arches, glasshouse, lights);
* the ground is a mocap body ``ground`` carrying grass, a two-lane road, lane
  marks and roadside posts; it slides backwards at the vehicle speed, modulo
  :data:`GROUND_PERIOD` (every pattern on it repeats over that length), and
  rises, falls and tilts with the road's long waves (:data:`GROUND_FOLLOWS_S`,
  :func:`ground_plane`): a hill lifts the road under the car and slopes it as
  the car climbs, a bump or the paper's sine moves the pads;
* the road pads of the four-post rig get posts under them;
* lights, shadows, fog and the cameras ``chase`` (three-quarter from behind),
  ``side`` and ``rear``, all following the chassis.

Every pose is a pure function of the trajectory (:func:`frame_poses`);
:class:`RenderScene` writes one into an ``MjData`` and runs the kinematics.
Nothing here steps the physics.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from models.conventions import CORNERS, IS_FRONT, WHEEL_COORDS, Coord
from models.errors import UserError
from models.mjcf import NAMES, build_spec
from models.params import VehicleParams
from sim.render.gl import select_backend

select_backend()  # before the first ``import mujoco`` of the process, if this is it

import mujoco  # noqa: E402

GROUND_PERIOD = 24.0
"""Length over which every pattern on the ground repeats, m: the ground shifts modulo it."""
GROUND_FOLLOWS_S = 1.0
"""The ground's height under each axle is the road's mean height under its two wheels
averaged over this window, centred on the frame, s (:func:`ground_plane`): it follows
a hill (the top of ``scenarios/hill_fuzzy_mr.toml``, 2 m over 6 s, to 4.5 cm) and not
the paper's 2 Hz sine (3.2 mm of its 20 mm within a second of the run's start or end,
where the window holds part of a period; 0.66 mm between) or a 5 cm bump (1.25 mm),
which the pads show."""
CAMERAS = NAMES.cameras
"""Camera names: ``chase`` (three-quarter from behind), ``side``, ``rear``."""
SHADOW_SIZE = 1024
"""Shadow map size, pixels: sharp enough at 360-pixel panels; 2048 costs 40 % more on llvmpipe."""

_ROAD_Z = -0.06  # road surface under the pads, m (the pads are 6 cm plates on it)
_LANE = 3.5  # lane width, m; the car runs in the middle of the right lane (y = 0)
_DASH, _DASH_PERIOD = 3.0, 12.0  # centre-line dash length and period, m
_POST_PERIOD = 12.0  # roadside post spacing, m
_VISIBLE = 96.0  # ground patterns extend this far ahead and behind, m
_FLOOR, _BELT, _ROOF = 0.20, 0.75, 1.40  # car body heights above the ground, m (visual only)
_GLASS_TOP = _ROOF - 0.06


_TEX_2D, _TEX_SKYBOX = mujoco.mjtTexture.mjTEXTURE_2D, mujoco.mjtTexture.mjTEXTURE_SKYBOX


def _quat_from_euler(euler: tuple[float, float, float]) -> list[float]:
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.asarray(euler, dtype=float), "xyz")  # MJCF's default sequence
    return quat.tolist()


def _geom(
    body: Any,
    *,
    name: str,
    type: str,
    material: str,
    size: tuple[float, ...] = (0.0,),
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    euler: tuple[float, float, float] | None = None,
    fromto: tuple[float, ...] | None = None,
    mesh: str | None = None,
) -> Any:
    """A visual geom: no mass, collides with nothing, group 1."""
    geom = body.add_geom(
        name=name,
        type=getattr(mujoco.mjtGeom, f"mjGEOM_{type.upper()}"),
        material=material,
        size=[*size, *([0.0] * (3 - len(size)))],
        pos=list(pos),
        contype=0,
        conaffinity=0,
        group=1,
        mass=0.0,
    )
    if euler is not None:
        geom.quat = _quat_from_euler(euler)
    if fromto is not None:
        geom.fromto = list(fromto)
    if mesh is not None:
        geom.meshname = mesh
    return geom


def _rgb(text: str) -> list[float]:
    return [float(v) for v in text.split()]


def _assets(spec: mujoco.MjSpec) -> None:
    builtin, mark = mujoco.mjtBuiltin, mujoco.mjtMark
    # random=0: MuJoCo's default sprinkles 1 % black dots (stars in the sky)
    spec.add_texture(name="sky", type=_TEX_SKYBOX, builtin=builtin.mjBUILTIN_GRADIENT,
                     rgb1=_rgb("0.6 0.75 0.9"), rgb2=_rgb("0.15 0.2 0.3"), width=512, height=512,
                     random=0.0)  # fmt: skip
    spec.add_texture(name="asphalt", type=_TEX_2D, builtin=builtin.mjBUILTIN_FLAT,
                     rgb1=_rgb(".25 .25 .27"), mark=mark.mjMARK_RANDOM, random=0.25,
                     markrgb=_rgb(".38 .38 .40"), width=512, height=512)  # fmt: skip
    spec.add_texture(name="grass", type=_TEX_2D, builtin=builtin.mjBUILTIN_CHECKER,
                     rgb1=_rgb(".30 .45 .22"), rgb2=_rgb(".25 .40 .19"), width=256, height=256,
                     random=0.0)  # fmt: skip
    for mat in (
        # texuniform: the tile size follows texrepeat, not the plane size; at 0.25 a
        # tile repeats every 8 m on these planes (checked in tests), dividing GROUND_PERIOD
        dict(name="asphalt", texture="asphalt", texrepeat=[0.25, 0.25], texuniform=True,
             reflectance=0.0),
        dict(name="grass", texture="grass", texrepeat=[0.25, 0.25], texuniform=True),
        dict(name="lane_paint", rgba=".92 .92 .88 1"),
        dict(name="post_white", rgba=".95 .95 .95 1"),
        dict(name="post_black", rgba=".05 .05 .05 1"),
        dict(name="window", rgba=".10 .13 .18 1", specular=0.9, shininess=0.9),
        dict(name="spoke", rgba=".25 .25 .28 1"),
        dict(name="trim", rgba=".12 .12 .13 1", specular=0.2),
        dict(name="headlamp", rgba="1 .97 .85 1", emission=1.0),
        dict(name="taillamp", rgba=".9 .05 .05 1", emission=0.8),
        dict(name="rig", rgba=".55 .57 .6 1", specular=0.6),
        dict(name="paint", rgba="0.75 0.12 0.1 1", specular=0.6, shininess=0.6),
        dict(name="tyre", rgba="0.08 0.08 0.08 1"),
        dict(name="rim", rgba="0.75 0.75 0.78 1", specular=0.8),
        dict(name="strut", rgba="0.9 0.7 0.1 1"),
        dict(name="pad", rgba="0.45 0.45 0.5 1"),
    ):  # fmt: skip
        texture = mat.pop("texture", None)
        if "rgba" in mat:
            mat["rgba"] = _rgb(mat["rgba"])
        material = spec.add_material(**mat)
        if texture is not None:
            textures = list(material.textures)
            textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
            material.textures = textures


def _glasshouse(spec: mujoco.MjSpec, params: VehicleParams) -> None:
    """A convex prism for the windows: wide at the belt line, narrower and shorter at the roof."""
    h, a, hw = params.ride_height, params.a, params.body_width / 2
    x_rear = (params.a - params.b) / 2.0 - params.body_length / 2.0
    belt, top = _BELT - h, _GLASS_TOP - h
    vertices = []
    for x_back, x_front, half_y, z in (
        (x_rear + 0.3, a - 0.1, hw - 0.1, belt),
        (x_rear + 0.95, a - 0.8, hw - 0.18, top),
    ):
        vertices += [(x, y, z) for x in (x_back, x_front) for y in (-half_y, half_y)]
    spec.add_mesh(name="glasshouse", uservert=np.ravel(vertices).tolist())


def _car_body(chassis: Any, params: VehicleParams) -> None:
    """A car shape on the chassis (visual only)."""
    r, h = params.wheel_radius, params.ride_height
    a, b = params.a, params.b
    length, width = params.body_length, params.body_width
    x_mid = (a - b) / 2.0  # body centred on the wheelbase
    x_front, x_rear = x_mid + length / 2.0, x_mid - length / 2.0
    floor, belt, roof, top = _FLOOR - h, _BELT - h, _ROOF - h, _GLASS_TOP - h  # CG frame
    arch = r + 0.06  # wheel-arch half length, m
    arch_top = 2 * r + 0.05 - h
    mid_z = (floor + belt) / 2

    def box(name: str, x0: float, x1: float, half_y: float, z0: float, z1: float, mat: str):
        _geom(chassis, name=name, type="box", material=mat,
              pos=((x0 + x1) / 2, 0, (z0 + z1) / 2),
              size=((x1 - x0) / 2, half_y, (z1 - z0) / 2))  # fmt: skip

    hw = width / 2
    inner = min(params.track_front, params.track_rear) / 2 - params.wheel_width / 2 - 0.03
    # Coplanar faces of overlapping boxes flicker (z-fighting): the tub between
    # the wheels is a centimetre inside the outer panels.
    box("shell", x_rear + 0.01, x_front - 0.01, inner, floor + 0.01, belt - 0.01, "paint")
    box("body_front", a + arch, x_front, hw, floor, belt, "paint")
    box("body_doors", -b + arch, a - arch, hw, floor, belt, "paint")
    box("body_rear", x_rear, -b - arch, hw, floor, belt, "paint")
    for name, x in (("fender_front", a), ("fender_rear", -b)):
        box(name, x - arch, x + arch, hw, arch_top, belt, "paint")
    # Glasshouse: a raked prism (windscreen, side and rear windows), then the roof.
    _geom(chassis, name="cabin", type="mesh", mesh="glasshouse", material="window")
    box("roof", x_rear + 0.95, a - 0.8, hw - 0.16, top, roof, "paint")
    box("bumper_front", x_front - 0.05, x_front + 0.05, hw + 0.01, floor, floor + 0.16, "trim")
    box("bumper_rear", x_rear - 0.05, x_rear + 0.05, hw + 0.01, floor, floor + 0.16, "trim")
    box("grille", x_front, x_front + 0.01, hw - 0.45, mid_z - 0.05, mid_z + 0.08, "trim")
    for side, y in (("L", hw - 0.22), ("R", -(hw - 0.22))):
        for name, x, mat in (("head", x_front + 0.005, "headlamp"),
                             ("tail", x_rear - 0.005, "taillamp")):  # fmt: skip
            _geom(chassis, name=f"{name}lamp_{side}", type="box", material=mat,
                  pos=(x, y, belt - 0.1), size=(0.012, 0.14, 0.045))  # fmt: skip


def _spinning_wheels(spec: mujoco.MjSpec, params: VehicleParams) -> None:
    """A tyre and rim on a child body of each wheel that turns on a hinge, and a strut."""
    r, h = params.wheel_radius, params.ride_height
    half_w = params.wheel_width / 2
    axle = (math.pi / 2, 0.0, 0.0)
    for corner, name in zip(CORNERS, NAMES.wheels, strict=True):
        wheel = spec.body(name)
        _geom(wheel, name=f"strut_{corner}", type="capsule", material="strut", size=(0.03,),
              fromto=(0, 0, r - h, 0, 0, 0.05))  # fmt: skip
        spin = wheel.add_body(name=f"spin_{corner}", pos=[0.0, 0.0, r - h])
        spin.explicitinertial = True
        spin.mass, spin.ipos, spin.inertia = 1.0, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]
        spin.add_joint(name=f"spin_{corner}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
        _geom(spin, name=f"rim_{corner}", type="cylinder", euler=axle, material="rim",
              size=(r * 0.62, half_w + 0.005))  # fmt: skip
        _geom(spin, name=f"tread_{corner}", type="cylinder", euler=axle, material="tyre",
              size=(r, half_w))  # fmt: skip
        # Three spokes across the rim, 60 degrees apart (six-fold symmetry):
        # at the paper's 20 m/s and 30 fps a frame turns the wheel 127 deg,
        # which a six-fold pattern shows turning forward, not backward.
        for k in range(3):
            angle = k * math.pi / 3
            _geom(spin, name=f"spoke_{corner}_{k}", type="box", material="spoke",
                  euler=(0, angle, 0), size=(0.6 * r, half_w + 0.008, 0.028))  # fmt: skip
        _geom(spin, name=f"hub_cap_{corner}", type="cylinder", material="trim",
              euler=axle, size=(0.05, half_w + 0.012))  # fmt: skip


def _ground(spec: mujoco.MjSpec) -> None:
    """A mocap body with the road and its surroundings; it slides backwards."""
    ground = spec.worldbody.add_body(name="ground", mocap=True, pos=[0.0, 0.0, 0.0])
    # Finite planes with a coarse grid: an infinite plane is drawn as a 1 m grid
    # out to the far clip, a heavy vertex load in every pass (lighting is uniform).
    extent = _VISIBLE + GROUND_PERIOD
    _geom(ground, name="grass", type="plane", size=(extent + 30, extent, 10),
          pos=(0, 0, _ROAD_Z - 0.01), material="grass")  # fmt: skip
    y_mid = _LANE / 2  # two lanes: ours at y in [-L/2, L/2], the other to its left
    _geom(ground, name="road", type="plane", material="asphalt", pos=(0, y_mid, _ROAD_Z),
          size=(extent, _LANE + 0.3, 10))  # fmt: skip
    mark_z = _ROAD_Z + 0.0015
    for name, y in (("edge_right", -_LANE / 2 - 0.1), ("edge_left", 1.5 * _LANE + 0.1)):
        _geom(ground, name=name, type="box", material="lane_paint", pos=(0, y, mark_z),
              size=(_VISIBLE + GROUND_PERIOD, 0.07, 0.001))  # fmt: skip
    n_dash = int((_VISIBLE + GROUND_PERIOD) // _DASH_PERIOD)
    for k in range(-n_dash, n_dash + 1):
        _geom(ground, name=f"dash_{k + n_dash}", type="box", material="lane_paint",
              pos=(k * _DASH_PERIOD, y_mid, mark_z), size=(_DASH / 2, 0.07, 0.001))  # fmt: skip
    n_post = int((_VISIBLE + GROUND_PERIOD) // _POST_PERIOD)
    for side, y, offset in (("R", -_LANE / 2 - 1.0, 0.0), ("L", 1.5 * _LANE + 1.0, 6.0)):
        for k in range(-n_post, n_post + 1):
            x = k * _POST_PERIOD + offset
            _geom(ground, name=f"post_{side}{k + n_post}", type="box", material="post_white",
                  pos=(x, y, _ROAD_Z + 0.5), size=(0.05, 0.05, 0.5))  # fmt: skip
            _geom(ground, name=f"band_{side}{k + n_post}", type="box", material="post_black",
                  pos=(x, y, _ROAD_Z + 0.85), size=(0.052, 0.052, 0.07))  # fmt: skip


def _rig_posts(spec: mujoco.MjSpec, params: VehicleParams) -> None:
    """A pad and a hydraulic post under each wheel: the four-post rig shows as the pads rise."""
    for corner, name in zip(CORNERS, NAMES.roads, strict=True):
        pad = spec.body(name)
        _geom(pad, name=f"pad_{corner}", type="box", material="pad", pos=(0, 0, -0.03),
              size=(0.25, params.wheel_width, 0.03))  # fmt: skip
        _geom(pad, name=f"rig_post_{corner}", type="cylinder", material="rig",
              pos=(0, 0, -0.06 - 0.3), size=(0.09, 0.3))  # fmt: skip


def _cameras(chassis: Any, params: VehicleParams) -> None:
    """Camera poses framing the car in a panel about 1.2 times wider than tall."""
    x_mid = (params.a - params.b) / 2.0
    for name, pos, target in (
        ("chase", (x_mid - 6.2, -4.6, 2.4), (x_mid + 0.2, 0.0, -0.1)),
        ("side", (x_mid, -6.6, 0.45), (x_mid, 0.0, 0.1)),
        ("rear", (x_mid - 8.0, -0.6, 1.3), (x_mid, 0.0, 0.0)),
    ):
        forward = np.subtract(target, pos)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        # The camera looks along its -z: the frame's columns are right, up, -forward.
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.column_stack((right, up, -forward)).ravel())
        chassis.add_camera(name=name, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, fovy=40.0,
                           pos=list(pos), quat=quat.tolist())  # fmt: skip


def _visual(spec: mujoco.MjSpec, *, width: int, height: int) -> None:
    vis = spec.visual
    vis.global_.offwidth, vis.global_.offheight = max(width, 64), max(height, 64)
    # No multisampling: on llvmpipe (Mesa on the CPU) it doubles the cost of a frame.
    vis.quality.shadowsize, vis.quality.offsamples = SHADOW_SIZE, 0
    vis.headlight.ambient = vis.headlight.diffuse = [0.35, 0.35, 0.35]
    vis.headlight.specular = [0.1, 0.1, 0.1]
    vis.map.znear, vis.map.zfar, vis.map.fogstart, vis.map.fogend = 0.01, 30.0, 5.0, 16.0
    vis.rgba.fog = vis.rgba.haze = [0.72, 0.8, 0.88, 1.0]
    spec.stat.center, spec.stat.extent = [0.0, 0.0, 0.3], 5.0


def render_spec(params: VehicleParams, *, width: int, height: int) -> mujoco.MjSpec:
    """The render-only model (see the module docstring): the physics spec plus the look.

    Args:
        params: the vehicle.
        width: widest image the model will be rendered at, pixels.
        height: tallest image, pixels.

    Returns:
        A fresh :class:`mujoco.MjSpec` (its own copy: the physics model is untouched).
    """
    spec = build_spec(params)  # a fresh spec of the physics model: bodies, tendons, no look
    _visual(spec, width=width, height=height)
    _assets(spec)
    _glasshouse(spec, params)
    chassis = spec.body(NAMES.chassis)
    _car_body(chassis, params)
    _cameras(chassis, params)
    _spinning_wheels(spec, params)
    _ground(spec)
    _rig_posts(spec, params)
    for site in spec.sites:
        site.group = 4  # hidden: MuJoCo draws site groups 0-2 by default
    directional = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    spec.worldbody.add_light(name="sun", pos=[2, -3, 6], dir=[-0.3, 0.4, -1], type=directional,
                             castshadow=True, diffuse=[0.8, 0.8, 0.8])  # fmt: skip
    spec.worldbody.add_light(name="fill", pos=[-4, 4, 5], dir=[0.5, -0.5, -1], type=directional,
                             castshadow=False, diffuse=[0.25, 0.25, 0.25])  # fmt: skip
    return spec


def render_mjcf(params: VehicleParams, *, width: int, height: int) -> str:
    """MJCF text of :func:`render_spec` (same arguments)."""
    spec = render_spec(params, width=width, height=height)
    spec.compile()
    return spec.to_xml()


def road_speed(traj: Any) -> float:
    """A trajectory's recorded forward speed, m/s; a run without one is refused, never guessed.

    Raises:
        UserError: the trajectory records no road speed.
    """
    if traj.road_speed is None:
        raise UserError(
            "this trajectory records no road speed (a custom road without 'speed'): "
            "cannot place the car along the road"
        )
    return traj.road_speed


@dataclasses.dataclass(frozen=True)
class FramePoses:
    """What the render model shows at each of ``n`` frame times (world frame, m, rad).

    Attributes:
        times: frame times, shape (n,), s.
        chassis_pos: chassis CG position, shape (n, 3).
        chassis_quat: chassis orientation (w, x, y, z), shape (n, 4).
        wheel_hop: wheel slide joints (``x_wheel``, exaggerated), shape (n, 4).
        wheel_spin: wheel rotation about the axle, shape (n,).
        road: road pad heights (exaggerated), shape (n, 4).
        ground_x: ground offset along ``x`` (backwards, modulo the period), shape (n,).
        ground_z: ground height under the CG (:func:`ground_plane`, exaggerated), shape (n,).
        ground_slope: the ground's rise along ``x`` (:func:`ground_plane`,
            exaggerated), shape (n,), m/m.
    """

    times: np.ndarray
    chassis_pos: np.ndarray
    chassis_quat: np.ndarray
    wheel_hop: np.ndarray
    wheel_spin: np.ndarray
    road: np.ndarray
    ground_x: np.ndarray
    ground_z: np.ndarray
    ground_slope: np.ndarray


def frame_times(duration: float, fps: float) -> np.ndarray:
    """Frame times ``k / fps`` covering ``[0, duration]``, shape (n,), s."""
    n = math.floor(duration * fps + 1e-9) + 1
    return np.arange(n) / fps


def frame_poses(
    t: np.ndarray,
    x: np.ndarray,
    road: np.ndarray,
    times: np.ndarray,
    *,
    params: VehicleParams,
    speed: float,
    exaggerate: float = 1.0,
) -> FramePoses:
    """Poses at the frame times, interpolated linearly in the recorded samples.

    The chassis orientation is roll about ``x`` then pitch about ``y`` (nose
    down), the inverse of :meth:`sim.mujoco_engine.MujocoCar.coords_from_qpos`.

    Args:
        t: sample times, shape (N,), s.
        x: coordinates (heave, roll, pitch, wheels), shape (N, 7).
        road: road heights under the wheels, shape (N, 4), m.
        times: frame times, shape (n,), s.
        params: the vehicle.
        speed: forward speed, m/s (the wheels turn and the ground moves with it).
        exaggerate: factor on every vertical motion (heave, roll, pitch,
            wheels, road); 1 shows the physics.

    Returns:
        The :class:`FramePoses`.
    """
    xi = np.stack([np.interp(times, t, x[:, j]) for j in range(x.shape[1])], axis=1)
    qi = np.stack([np.interp(times, t, road[:, j]) for j in range(road.shape[1])], axis=1)
    xi *= exaggerate
    half_roll, half_pitch = xi[:, Coord.ROLL] / 2, xi[:, Coord.PITCH] / 2
    cr, sr, cp, sp = np.cos(half_roll), np.sin(half_roll), np.cos(half_pitch), np.sin(half_pitch)
    quat = np.stack((cp * cr, cp * sr, sp * cr, -sp * sr), axis=1)  # q_pitch(y) * q_roll(x)
    pos = np.zeros((len(times), 3))
    pos[:, 2] = params.ride_height + xi[:, Coord.HEAVE]
    distance = speed * times
    ground_z, ground_slope = ground_plane(t, road, times, params=params)
    return FramePoses(
        times=times,
        chassis_pos=pos,
        chassis_quat=quat,
        wheel_hop=xi[:, WHEEL_COORDS],
        wheel_spin=distance / params.wheel_radius,
        road=qi * exaggerate,
        ground_x=-np.mod(distance, GROUND_PERIOD),
        ground_z=ground_z * exaggerate,
        ground_slope=ground_slope * exaggerate,
    )


def ground_plane(
    t: np.ndarray, road: np.ndarray, times: np.ndarray, *, params: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """The ground as a plane through the road's long waves: its height under the CG
    and its slope along ``x`` at ``times``, from the :func:`window_mean` of the front
    wheels and that of the rear wheels at their axles (``a`` ahead of the CG, ``b``
    behind). A hill slopes the ground under a climbing car: both pads then sit on it
    (one level through the four put the rear pads below the road and the front above
    it, by the slope times half the wheelbase: 7.0 cm on the hill scenario's steepest
    5.2 %). A bump or a sine moves neither level by more than millimetres.

    Args:
        t: sample times, shape (N,), s.
        road: road heights under the wheels, shape (N, 4), m.
        times: where the ground is wanted, shape (n,), s.
        params: the vehicle (its axles).

    Returns:
        ``(height under the CG, m; slope, m/m)``, each of shape (n,).
    """
    front = np.asarray(IS_FRONT)
    level_front = window_mean(t, road[:, front].mean(axis=1), times)
    level_rear = window_mean(t, road[:, ~front].mean(axis=1), times)
    slope = (level_front - level_rear) / (params.a + params.b)
    return level_rear + slope * params.b, slope


def window_mean(t: np.ndarray, level: np.ndarray, times: np.ndarray) -> np.ndarray:
    """A recorded height ``level`` (shape (N,), m, at the sample times ``t``) averaged
    over :data:`GROUND_FOLLOWS_S` centred on each of ``times``, from the samples
    (trapezoids), m. Beyond the run it counts at its mean over the run's first or
    last window (its end sample would lift the ground by whatever phase a wave
    ended in)."""
    width = GROUND_FOLLOWS_S
    if len(t) < 2:  # one sample: no window to average over
        return np.full(len(times), float(level[0]))

    def area_of(tt: np.ndarray, ll: np.ndarray) -> np.ndarray:
        return np.concatenate(([0.0], np.cumsum(np.diff(tt) * (ll[1:] + ll[:-1]) / 2)))

    area = area_of(t, level)
    span = min(width, t[-1] - t[0])  # > 0: a trajectory's t strictly increases
    first = np.interp(t[0] + span, t, area) / span
    last = (area[-1] - np.interp(t[-1] - span, t, area)) / span
    # Flat padding, stepping to the held means at the run's ends (a repeated time:
    # a trapezoid of no width, so the area stays continuous there).
    t = np.concatenate(([t[0] - width, t[0]], t, [t[-1], t[-1] + width]))
    level = np.concatenate(([first, first], level, [last, last]))
    area = area_of(t, level)
    return (np.interp(times + width / 2, t, area) - np.interp(times - width / 2, t, area)) / width


class RenderScene:
    """The compiled render model of one vehicle, with its named index arrays.

    Args:
        params: the vehicle.
        width: widest image it will be rendered at, pixels.
        height: tallest image, pixels.
    """

    def __init__(self, params: VehicleParams, *, width: int, height: int) -> None:
        self.params = params
        self.model = render_spec(params, width=width, height=height).compile()
        m = self.model
        free = m.joint(NAMES.free_joint)
        self._free = int(free.qposadr[0])
        self._hop = np.array([m.jnt_qposadr[m.joint(n).id] for n in NAMES.joints])
        self._spin = np.array([m.jnt_qposadr[m.joint(f"spin_{c}").id] for c in CORNERS])
        self._road = np.array([m.body_mocapid[m.body(n).id] for n in NAMES.roads])
        self._ground = int(m.body_mocapid[m.body("ground").id])
        self._road_base = m.body_pos[[m.body(n).id for n in NAMES.roads]].copy()

    def new_data(self) -> mujoco.MjData:
        """Fresh ``MjData`` for this model."""
        return mujoco.MjData(self.model)

    def set_pose(self, data: mujoco.MjData, poses: FramePoses, k: int) -> None:
        """Pose ``data`` as frame ``k`` of ``poses`` and compute its kinematics."""
        f = self._free
        data.qpos[f : f + 3] = poses.chassis_pos[k]
        data.qpos[f + 3 : f + 7] = poses.chassis_quat[k]
        data.qpos[self._hop] = poses.wheel_hop[k]
        data.qpos[self._spin] = poses.wheel_spin[k]
        data.mocap_pos[self._road] = self._road_base
        data.mocap_pos[self._road, 2] += poses.road[k]
        # The ground's origin slides along x; on the tilted plane through the height
        # under the CG it lies slope * x higher, turned nose-up by atan(slope) about y.
        x0, slope = poses.ground_x[k], poses.ground_slope[k]
        half = -math.atan(slope) / 2.0  # a turn about +y lowers +x: minus to raise it
        data.mocap_pos[self._ground] = (x0, 0.0, poses.ground_z[k] + slope * x0)
        data.mocap_quat[self._ground] = (math.cos(half), 0.0, math.sin(half), 0.0)
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)  # subtree centres of mass: the trackcom cameras
        mujoco.mj_camlight(self.model, data)
