"""The MJCF full-car model, built from :class:`VehicleParams`.

Layout (every element named; the names are in :data:`NAMES`):

* ``chassis``: a free body at the CG with mass m1 and diagonal inertia
  (roll m2, pitch m3, assumed yaw); ``x`` forward, ``y`` left, ``z`` up.
* ``wheel_<C>``: a wheel body on the vertical slide joint ``hop_<C>``, so its
  joint coordinate *is* the paper's absolute wheel displacement ``x_wheel``.
* ``road_<C>``: a mocap body under each wheel, driven kinematically by the
  runner (``data.mocap_pos[:, 2]`` is the road height).
* ``tyre_<C>``: an undamped spatial tendon of stiffness ``k_t`` from the wheel
  centre to the road pad: the paper's tyre spring ``k_t (q - x_wheel)``.
* ``susp_<C>``: the suspension: a spatial tendon with the spring stiffness
  ``k_s`` and the passive damping ``c_s``, from the chassis corner up to an
  anchor on the wheel :data:`SUSPENSION_ANCHOR_HEIGHT` above it. Its length
  is ``const - d`` (``d`` the suspension extension), so it acts exactly as the
  paper's strut; hanging the chassis from anchors above (a tendon in tension)
  makes it laterally stable, where a compressed strut from below would be a
  negative horizontal stiffness and let the free chassis wander.
* ``damper_<C>``: a motor on the suspension tendon with ``gear = -1``, so a
  positive control pushes the body up and the wheel down (``B = T'``).

Spring lengths are preloaded so that, with gravity on, the static
equilibrium is the design ride height (every ``qpos`` at its design value);
``preload=False`` leaves the springs unloaded there, so the car sags by
:meth:`FullCarLinear.static_deflection`.

Map to the seven coordinates: heave = chassis ``z`` minus ride height, roll =
rotation about ``x`` (left up), pitch = rotation about ``y`` (nose down),
``x_wheel_i`` = ``qpos(hop_i)``. The chassis corners sit at the CG height, so
pitch and roll move them vertically only (to first order), as in the model.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from models.conventions import CORNERS
from models.linear import FullCarLinear
from models.params import VehicleParams

SUSPENSION_ANCHOR_HEIGHT = 2.0
"""Height of each suspension tendon's anchor above its wheel centre, m.

Long enough that the tendon stays vertical to 1e-3 rad when the chassis
corner moves a millimetre sideways; it does not enter the vertical dynamics.
"""


@dataclasses.dataclass(frozen=True)
class ModelNames:
    """Names of the elements of the MJCF model, corner order FL RL FR RR."""

    chassis: str = "chassis"
    free_joint: str = "chassis_free"
    imu: str = "imu"
    wheels: tuple[str, ...] = tuple(f"wheel_{c}" for c in CORNERS)
    joints: tuple[str, ...] = tuple(f"hop_{c}" for c in CORNERS)
    roads: tuple[str, ...] = tuple(f"road_{c}" for c in CORNERS)
    tyres: tuple[str, ...] = tuple(f"tyre_{c}" for c in CORNERS)
    struts: tuple[str, ...] = tuple(f"susp_{c}" for c in CORNERS)
    actuators: tuple[str, ...] = tuple(f"damper_{c}" for c in CORNERS)
    corner_sites: tuple[str, ...] = tuple(f"corner_{c}" for c in CORNERS)
    hub_sites: tuple[str, ...] = tuple(f"hub_{c}" for c in CORNERS)
    strut_anchor_sites: tuple[str, ...] = tuple(f"strut_anchor_{c}" for c in CORNERS)
    contact_sites: tuple[str, ...] = tuple(f"contact_{c}" for c in CORNERS)
    cameras: tuple[str, ...] = ("chase", "side", "rear")


NAMES = ModelNames()


def _fmt(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def build_mjcf(
    params: VehicleParams,
    *,
    timestep: float = 0.001,
    preload: bool = True,
    gravity: bool = True,
    integrator: str = "RK4",
) -> str:
    """MJCF text of the full car on four kinematic road pads.

    Args:
        params: the vehicle.
        timestep: simulation timestep, s.
        preload: preload the suspension springs and tyres so that the static
            equilibrium under gravity is the design ride height. Without it
            the springs are unloaded at the design height and the car sags by
            :meth:`FullCarLinear.static_deflection`.
        gravity: gravity on (``-params.gravity`` along ``z``) or off.
        integrator: MuJoCo integrator name (``RK4``, ``Euler``, ``implicitfast``).

    Returns:
        The MJCF document; ``mujoco.MjModel.from_xml_string`` compiles it.
    """
    lin = FullCarLinear(params)
    susp_load, tyre_load = lin.static_loads() if preload else (np.zeros(4), np.zeros(4))
    k_s, c_s, k_t = params.k_susp, params.c_susp, params.k_tyres
    xs, ys = params.corner_x, params.corner_y
    h = params.ride_height
    r = params.wheel_radius
    g = params.gravity if gravity else 0.0
    # Suspension tendon: length L = anchor height at rest; tension k (L - L0)
    # lifts the corner by the static spring load.
    strut_rest = SUSPENSION_ANCHOR_HEIGHT - susp_load / k_s
    # Tyre tendon from road surface to wheel centre, length r at rest; it
    # pushes the wheel up by the static tyre load (compression: L < L0).
    tyre_rest = r + tyre_load / k_t
    wheel_z = r - h  # wheel centre below the wheel body frame (which is at CG height)

    wheels, roads, tendons, actuators, sensors = [], [], [], [], []
    for i, corner in enumerate(CORNERS):
        spin = "1.5707963267948966 0 0"
        wheels.append(f"""
    <body name="{NAMES.wheels[i]}" pos="{_fmt(xs[i], ys[i], h)}">
      <joint name="{NAMES.joints[i]}" type="slide" axis="0 0 1"/>
      <inertial pos="{_fmt(0, 0, wheel_z)}" mass="{_fmt(params.wheel_mass[i])}"
                diaginertia="1.0 1.5 1.0"/>
      <site name="{NAMES.hub_sites[i]}" pos="{_fmt(0, 0, wheel_z)}" size="0.01"/>
      <site name="{NAMES.strut_anchor_sites[i]}" pos="{_fmt(0, 0, SUSPENSION_ANCHOR_HEIGHT)}"
            size="0.01"/>
      <geom name="rim_{corner}" class="visual" type="cylinder" pos="{_fmt(0, 0, wheel_z)}"
            euler="{spin}" size="{_fmt(r * 0.62, params.wheel_width / 2 + 0.005)}" material="rim"/>
      <geom name="tread_{corner}" class="visual" type="cylinder" pos="{_fmt(0, 0, wheel_z)}"
            euler="{spin}" size="{_fmt(r, params.wheel_width / 2)}" material="tyre"/>
      <geom name="strut_{corner}" class="visual" type="capsule"
            fromto="{_fmt(0, 0, wheel_z, 0, 0, 0.05)}" size="0.03" material="strut"/>
    </body>""")
        roads.append(f"""
    <body name="{NAMES.roads[i]}" mocap="true" pos="{_fmt(xs[i], ys[i], 0)}">
      <geom name="pad_{corner}" class="visual" type="box" pos="0 0 -0.03"
            size="{_fmt(0.25, params.wheel_width, 0.03)}" material="pad"/>
      <site name="{NAMES.contact_sites[i]}" pos="0 0 0" size="0.01"/>
    </body>""")
        tendons.append(f"""
    <spatial name="{NAMES.tyres[i]}" stiffness="{_fmt(k_t[i])}" springlength="{_fmt(tyre_rest[i])}"
             damping="0" width="0.002" rgba="0 0 0 0">
      <site site="{NAMES.contact_sites[i]}"/>
      <site site="{NAMES.hub_sites[i]}"/>
    </spatial>
    <spatial name="{NAMES.struts[i]}" stiffness="{_fmt(k_s[i])}" damping="{_fmt(c_s[i])}"
             springlength="{_fmt(strut_rest[i])}" width="0.002" rgba="0 0 0 0">
      <site site="{NAMES.corner_sites[i]}"/>
      <site site="{NAMES.strut_anchor_sites[i]}"/>
    </spatial>""")
        actuators.append(
            f'\n    <motor name="{NAMES.actuators[i]}" tendon="{NAMES.struts[i]}" gear="-1"/>'
        )
        sensors.append(f"""
    <jointpos name="wheel_pos_{corner}" joint="{NAMES.joints[i]}"/>
    <tendonpos name="strut_len_{corner}" tendon="{NAMES.struts[i]}"/>
    <tendonpos name="tyre_len_{corner}" tendon="{NAMES.tyres[i]}"/>
    <actuatorfrc name="damper_force_{corner}" actuator="{NAMES.actuators[i]}"/>""")

    corners = "".join(
        f"""
      <site name="{NAMES.corner_sites[i]}" pos="{_fmt(xs[i], ys[i], 0)}" size="0.02"/>"""
        for i in range(len(CORNERS))
    )
    half = (params.body_length / 2, params.body_width / 2, params.body_height / 2)
    body_z = r + 0.12 + half[2] - h  # shell floor 12 cm above the wheel centres
    return f"""<mujoco model="full_car">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_fmt(timestep)}" gravity="0 0 {_fmt(-g)}" integrator="{integrator}">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="1920" offheight="1080"/>
    <quality shadowsize="4096"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.34 0.36" rgb2="0.22 0.23 0.25"
             width="512" height="512" mark="edge" markrgb="0.8 0.8 0.8"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.15 0.2 0.3"
             width="512" height="512"/>
    <material name="ground" texture="grid" texrepeat="2 2" texuniform="true" reflectance="0.05"/>
    <material name="paint" rgba="0.75 0.12 0.1 1" specular="0.6" shininess="0.6"/>
    <material name="glass" rgba="0.2 0.3 0.4 0.9" specular="0.9"/>
    <material name="tyre" rgba="0.08 0.08 0.08 1"/>
    <material name="rim" rgba="0.75 0.75 0.78 1" specular="0.8"/>
    <material name="strut" rgba="0.9 0.7 0.1 1"/>
    <material name="pad" rgba="0.45 0.45 0.5 1"/>
  </asset>
  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="2 -3 6" dir="-0.3 0.4 -1" directional="true" castshadow="true"
           diffuse="0.8 0.8 0.8"/>
    <geom name="ground" class="visual" type="plane" pos="0 0 -0.06" size="0 0 1" material="ground"/>
    <body name="{NAMES.chassis}" pos="{_fmt(0, 0, h)}">
      <freejoint name="{NAMES.free_joint}"/>
      <inertial pos="0 0 0" mass="{_fmt(params.m_body)}"
                diaginertia="{_fmt(params.i_roll, params.i_pitch, params.i_yaw)}"/>
      <site name="{NAMES.imu}" pos="0 0 0" size="0.03"/>{corners}
      <geom name="shell" class="visual" type="box" pos="{_fmt(0, 0, body_z)}"
            size="{_fmt(*half)}" material="paint"/>
      <geom name="cabin" class="visual" type="box"
            pos="{_fmt(-0.2, 0, body_z + half[2] + 0.2)}"
            size="{_fmt(half[0] * 0.5, half[1] * 0.9, 0.2)}" material="glass"/>
      <camera name="chase" mode="trackcom" pos="-6.5 -5.5 3.2" xyaxes="0.65 -0.76 0 0.3 0.26 0.92"/>
      <camera name="side" mode="trackcom" pos="0 -7.5 0.6" xyaxes="1 0 0 0 0.1 1"/>
      <camera name="rear" mode="trackcom" pos="-8 0 1.2" xyaxes="0 -1 0 0.12 0 1"/>
    </body>{"".join(wheels)}{"".join(roads)}
  </worldbody>
  <tendon>{"".join(tendons)}
  </tendon>
  <actuator>{"".join(actuators)}
  </actuator>
  <sensor>
    <accelerometer name="imu_acc" site="{NAMES.imu}"/>
    <framepos name="chassis_pos" objtype="body" objname="{NAMES.chassis}"/>{"".join(sensors)}
  </sensor>
</mujoco>
"""
