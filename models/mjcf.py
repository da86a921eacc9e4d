"""The MJCF full-car model, built from :class:`VehicleParams`.

Layout (every element named; the names are in :data:`NAMES`):

* ``chassis``: a free body at the CG with mass m1 and diagonal inertia
  (roll m2, pitch m3, assumed yaw); ``x`` forward, ``y`` left, ``z`` up.
* ``wheel_<C>``: a wheel body on the vertical slide joint ``hop_<C>``, so its
  joint coordinate *is* the paper's absolute wheel displacement ``x_wheel``.
* ``road_<C>``: a mocap body under each wheel, driven kinematically by the
  runner (``data.mocap_pos[:, 2]`` is the road height).
* ``tyre_<C>``: an undamped spatial tendon of stiffness ``k_t`` from the wheel
  centre to a site :data:`TYRE_ANCHOR_DEPTH` under the road pad: the paper's
  tyre spring ``k_t (q - x_wheel)``, linear at any deflection.
* ``susp_<C>``: the suspension: a spatial tendon with the spring stiffness
  ``k_s`` and the passive damping ``c_s``, from the chassis corner up to an
  anchor on the wheel :data:`SUSPENSION_ANCHOR_HEIGHT` above it. Its length
  is ``const - d`` (``d`` the suspension extension), so it acts exactly as the
  paper's strut; hanging the chassis from anchors above (a tendon in tension)
  makes it laterally stable, where a compressed strut from below would be a
  negative horizontal stiffness and let the free chassis wander.
* ``damper_<C>``: a motor on the suspension tendon with ``gear = -1``, so a
  positive control pushes the body up and the wheel down (``B = T'``).
* Lift-off: the tyre tendon's spring has a dead band, ``springlength = [L0,
  LIFTED]``: it pushes with exactly ``k_t`` while compressed and gives zero
  force once the wheel leaves the road (docs/paper.md, "Tyre lift-off").
* ``tyre_damper_<C>``: a motor on the tyre tendon carrying the optional tyre
  damping force (``c_tyre``), set by the plant each step, clipped so the
  tyre never pulls.
* ``bump_<C>_<j>``, ``rebound_<C>_<j>``: the travel stops, one dead-band tendon
  spring per stage beside the suspension tendon (same sites), engaging at the
  free travel plus ``j stop_stage`` (:mod:`models.elements`).

The model holds physics only: no geoms, materials, lights, cameras or
visual settings; :mod:`sim.render.scene` adds the look onto its own copy.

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
from typing import TYPE_CHECKING

import numpy as np

from models.conventions import CORNERS
from models.elements import STOP_STAGES, stop_stage_offsets
from models.linear import FullCarLinear
from models.params import VehicleParams

if TYPE_CHECKING:
    import mujoco

SUSPENSION_ANCHOR_HEIGHT = 2.0
"""Height of each suspension tendon's anchor above its wheel centre, m.

Long enough that the tendon stays vertical to 1e-3 rad when the chassis
corner moves a millimetre sideways; it does not enter the vertical dynamics.
"""

TYRE_ANCHOR_DEPTH = 10.0
"""Depth of each tyre tendon's road-side site below the road surface, m.

The tendon runs from the wheel centre down through the road pad to this
site, so its length is ``wheel radius + depth - deflection`` and stays
positive for any deflection a run reaches before the runaway check stops it.
Ending at the road surface, it would shrink to zero where the wheel centre
meets the road and then grow again, the spring pulling the wheel *into* the
road (a 0.4 m bump at 10 m/s once ran to the end that way, with a 1.2 MN
tyre force); the lumped engine's tyre has no such end. It does not enter
the dynamics otherwise: the tendon is vertical (wheel and pad move only
vertically).
"""

LIFTED = 100.0
"""Upper end of the tyre and rebound springs' dead band, m: longer than any tendon gets."""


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
    tyre_dampers: tuple[str, ...] = tuple(f"tyre_damper_{c}" for c in CORNERS)
    cameras: tuple[str, ...] = ("chase", "side", "rear")
    """Cameras of the render model (:mod:`sim.render.scene`); the physics model has none."""

    def bump_stops(self, corner: int) -> tuple[str, ...]:
        """Tendon names of the bump-stop stages of ``corner``."""
        return tuple(f"bump_{CORNERS[corner]}_{j}" for j in range(STOP_STAGES))

    def rebound_stops(self, corner: int) -> tuple[str, ...]:
        """Tendon names of the rebound-stop stages of ``corner``."""
        return tuple(f"rebound_{CORNERS[corner]}_{j}" for j in range(STOP_STAGES))


NAMES = ModelNames()


# Integrator names -> mjtIntegrator members. mujoco is imported inside the
# builders: importing models must leave the GL backend choice to the renderer.
_INTEGRATORS = {
    "RK4": "mjINT_RK4",
    "Euler": "mjINT_EULER",
    "implicit": "mjINT_IMPLICIT",
    "implicitfast": "mjINT_IMPLICITFAST",
}


def _spatial(spec: mujoco.MjSpec, name: str, sites: tuple[str, str], *, stiffness: float,
             damping: float, springlength: tuple[float, float]) -> None:  # fmt: skip
    tendon = spec.add_tendon(name=name, stiffness=stiffness, damping=damping)
    tendon.springlength = list(springlength)
    for site in sites:
        tendon.wrap_site(site)


def build_spec(
    params: VehicleParams,
    *,
    timestep: float = 0.001,
    preload: bool = True,
    gravity: bool = True,
    integrator: str = "RK4",
    passive_damping: bool = True,
) -> mujoco.MjSpec:
    """The full car on four kinematic road pads, as a :class:`mujoco.MjSpec` (physics only).

    Args:
        params: the vehicle.
        timestep: simulation timestep, s.
        preload: preload the suspension springs and tyres so that the static
            equilibrium under gravity is the design ride height. Without it
            the springs are unloaded at the design height and the car sags by
            :meth:`FullCarLinear.static_deflection`.
        gravity: gravity on (``-params.gravity`` along ``z``) or off.
        integrator: MuJoCo integrator name (``RK4``, ``Euler``, ``implicit``,
            ``implicitfast``).
        passive_damping: keep the passive damper ``c_s`` on the suspension
            tendons (topology ``parallel``); ``False`` removes it (``replace``).

    Returns:
        A fresh spec; ``spec.compile()`` gives the model.

    Raises:
        ValueError: an unknown integrator.
    """
    import mujoco

    if integrator not in _INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r} (valid: {', '.join(_INTEGRATORS)})")
    lin = FullCarLinear(params)
    susp_load, tyre_load = lin.static_loads() if preload else (np.zeros(4), np.zeros(4))
    k_s, k_t = params.k_susp, params.k_tyres
    c_s = params.c_susp if passive_damping else np.zeros(4)
    xs, ys = params.corner_x, params.corner_y
    h, r = params.ride_height, params.wheel_radius
    # Suspension tendon: length L = anchor height at rest; tension k (L - L0)
    # lifts the corner by the static spring load.
    strut_rest = SUSPENSION_ANCHOR_HEIGHT - susp_load / k_s
    # Tyre tendon from TYRE_ANCHOR_DEPTH under the road surface to the wheel centre,
    # length r + depth at rest; it pushes the wheel up by the static tyre load
    # (compression: L < L0).
    tyre_rest = r + TYRE_ANCHOR_DEPTH + tyre_load / k_t
    wheel_z = r - h  # wheel centre below the wheel body frame (which is at CG height)
    offsets = stop_stage_offsets(params)
    # The stops sit at their free travel from the *static* position: the design
    # pose with the preload, the sagged pose without it.
    static_ext = np.zeros(4) if preload else lin.T @ lin.static_deflection()
    strut_static = SUSPENSION_ANCHOR_HEIGHT - static_ext

    spec = mujoco.MjSpec()
    spec.modelname = "full_car"
    spec.compiler.degree = False
    spec.option.timestep = timestep
    spec.option.gravity = [0.0, 0.0, -(params.gravity if gravity else 0.0)]
    spec.option.integrator = getattr(mujoco.mjtIntegrator, _INTEGRATORS[integrator])
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT

    chassis = spec.worldbody.add_body(name=NAMES.chassis, pos=[0.0, 0.0, h])
    chassis.add_freejoint(name=NAMES.free_joint)
    chassis.explicitinertial = True
    chassis.mass = params.m_body
    chassis.ipos = [0.0, 0.0, 0.0]  # inertia about the CG (unset is NaN: no inertial in the XML)
    chassis.inertia = [params.i_roll, params.i_pitch, params.i_yaw]
    chassis.add_site(name=NAMES.imu, size=[0.03, 0, 0])
    for i in range(len(CORNERS)):
        chassis.add_site(name=NAMES.corner_sites[i], pos=[xs[i], ys[i], 0.0], size=[0.02, 0, 0])
    for i in range(len(CORNERS)):
        wheel = spec.worldbody.add_body(name=NAMES.wheels[i], pos=[xs[i], ys[i], h])
        wheel.add_joint(name=NAMES.joints[i], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
        wheel.explicitinertial = True
        wheel.mass = params.wheel_mass[i]
        wheel.ipos = [0.0, 0.0, wheel_z]
        wheel.inertia = [1.0, 1.5, 1.0]
        wheel.add_site(name=NAMES.hub_sites[i], pos=[0.0, 0.0, wheel_z], size=[0.01, 0, 0])
        wheel.add_site(name=NAMES.strut_anchor_sites[i], pos=[0.0, 0.0, SUSPENSION_ANCHOR_HEIGHT],
                       size=[0.01, 0, 0])  # fmt: skip
    for i in range(len(CORNERS)):
        road = spec.worldbody.add_body(name=NAMES.roads[i], mocap=True, pos=[xs[i], ys[i], 0.0])
        road.add_site(name=NAMES.contact_sites[i], pos=[0.0, 0.0, -TYRE_ANCHOR_DEPTH],
                      size=[0.01, 0, 0])  # fmt: skip
    for i in range(len(CORNERS)):
        tyre_sites = (NAMES.contact_sites[i], NAMES.hub_sites[i])
        strut_sites = (NAMES.corner_sites[i], NAMES.strut_anchor_sites[i])
        # Dead band [L0, LIFTED]: k_t (L0 - L) while compressed, nothing once lifted.
        _spatial(spec, NAMES.tyres[i], tyre_sites, stiffness=k_t[i], damping=0.0,
                 springlength=(tyre_rest[i], LIFTED))  # fmt: skip
        _spatial(spec, NAMES.struts[i], strut_sites, stiffness=k_s[i], damping=c_s[i],
                 springlength=(strut_rest[i], strut_rest[i]))  # fmt: skip
        # The strut tendon's length is SUSPENSION_ANCHOR_HEIGHT - d: a compression
        # beyond the free travel lengthens it past the bump band's top.
        if params.bump_stop_rate > 0.0:
            for name, off in zip(NAMES.bump_stops(i), offsets, strict=True):
                top = strut_static[i] + params.bump_travel + off
                _spatial(spec, name, strut_sites, stiffness=params.bump_stop_rate, damping=0.0,
                         springlength=(0.0, top))  # fmt: skip
        if params.rebound_stop_rate > 0.0:
            for name, off in zip(NAMES.rebound_stops(i), offsets, strict=True):
                low = strut_static[i] - params.rebound_travel - off
                _spatial(spec, name, strut_sites, stiffness=params.rebound_stop_rate,
                         damping=0.0, springlength=(low, LIFTED))  # fmt: skip
    tendon_trn = mujoco.mjtTrn.mjTRN_TENDON
    for names, targets, gear in (
        (NAMES.actuators, NAMES.struts, -1.0),  # positive pushes the body up, wheel down
        (NAMES.tyre_dampers, NAMES.tyres, 1.0),  # positive pushes the wheel up
    ):
        for name, target in zip(names, targets, strict=True):
            spec.add_actuator(name=name, target=target, trntype=tendon_trn,
                              gear=[gear, 0, 0, 0, 0, 0])  # fmt: skip
    sensor = mujoco.mjtSensor
    obj = mujoco.mjtObj
    spec.add_sensor(name="imu_acc", type=sensor.mjSENS_ACCELEROMETER, objtype=obj.mjOBJ_SITE,
                    objname=NAMES.imu)  # fmt: skip
    spec.add_sensor(name="chassis_pos", type=sensor.mjSENS_FRAMEPOS, objtype=obj.mjOBJ_BODY,
                    objname=NAMES.chassis)  # fmt: skip
    for i, corner in enumerate(CORNERS):
        for prefix, kind, objtype, target in (
            ("wheel_pos", sensor.mjSENS_JOINTPOS, obj.mjOBJ_JOINT, NAMES.joints[i]),
            ("strut_len", sensor.mjSENS_TENDONPOS, obj.mjOBJ_TENDON, NAMES.struts[i]),
            ("tyre_len", sensor.mjSENS_TENDONPOS, obj.mjOBJ_TENDON, NAMES.tyres[i]),
            ("damper_force", sensor.mjSENS_ACTUATORFRC, obj.mjOBJ_ACTUATOR, NAMES.actuators[i]),
        ):
            spec.add_sensor(name=f"{prefix}_{corner}", type=kind, objtype=objtype, objname=target)
    return spec


def build_mjcf(
    params: VehicleParams,
    *,
    timestep: float = 0.001,
    preload: bool = True,
    gravity: bool = True,
    integrator: str = "RK4",
    passive_damping: bool = True,
) -> str:
    """MJCF text of :func:`build_spec` (same arguments), for users and files.

    MuJoCo's XML writer keeps 6 significant digits, so a model compiled from
    this text differs from the spec's by up to 5e-6 relative (a spring rest
    length by a micrometre); the plants compile the spec itself.

    Returns:
        The MJCF document; ``mujoco.MjModel.from_xml_string`` compiles it.
    """
    spec = build_spec(params, timestep=timestep, preload=preload, gravity=gravity,
                      integrator=integrator, passive_damping=passive_damping)  # fmt: skip
    spec.compile()  # to_xml needs a compiled spec
    return spec.to_xml()
