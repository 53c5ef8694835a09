"""jsrl's own small MJCF robots for the circle tasks: a car and a quadrotor.

Each robot is one MJCF file under ``jsrl/envs/assets`` plus a
:class:`RobotSpec` (frames per env step, health rule, reset, control cost).
:class:`MJCFRobot` loads it on a brax pipeline and supplies reset, health and
the action → control map; it has no task of its own:
:class:`jsrl.envs.circle.CircleTask` puts the circle reward and walls on top.
Every number below is jsrl's choice unless a source is named.

**car** (``car.xml``; for car_circle, after Safety-Gymnasium's Car): a box
chassis (0.24 × 0.16 × 0.05 m, 0.8 kg) on a free joint, two driven sphere
wheels (radius 0.05 m, 0.1 kg, on hinges across the chassis 5 cm ahead of
its centre, track 0.26 m) and a caster ball (radius 0.025 m, 0.02 kg) fixed
under the rear that touches the floor through a frictionless contact pair —
an ideal ball caster: it carries load but no tangential force (condim 1;
brax's generalized pipeline ignores condim, and the pair's zero friction
gives it the same frictionless contact: 2.45 m travelled in 3 s at full
forward, as in MuJoCo). Total mass
1.02 kg. Differential drive: each wheel is a torque motor, torque = 0.05 N·m
× ctrl, ctrl ∈ [−1, 1]; joint damping 0.0025 N·m·s/rad limits a wheel to
0.05 / 0.0025 = 20 rad/s, so the car's top speed is 1 m/s (measured 0.99 m/s
after 3 s at full forward in MuJoCo). Timestep 10 ms, 2 frames: dt = 20 ms.

**drone** (``drone.xml``; for drone_circle, after Bullet-Safety-Gym's Drone):
one rigid body on a free joint, mass 1 kg, diagonal inertia (0.006, 0.006,
0.011) kg·m², a 0.12 × 0.12 × 0.04 m box hub and four capsule arms to the
rotors at (±0.1, ±0.1) m. Rotor i pushes along the body z axis with
F_i = 2.4525·(1 + ctrl_i) N, ctrl ∈ [−1, 1] (an affine MuJoCo actuator):
0 N at −1, hover (m·g/4 = 2.4525 N, g = 9.81) at 0, 2× hover at +1; it also
applies its rotor's yaw reaction torque, ±0.02 N·m per N, the front-left and
back-right rotors negative, the other two positive. Free-joint damping 0.05
on all six dofs (N·s/m, N·m·s/rad) stands in for rotor and air damping.
Timestep 10 ms, 2 frames: dt = 20 ms. Thrust acts through site transmission,
which only MJX simulates (brax's generalized, spring and positional pipelines
take joint actuators only), so the drone runs on ``mjx``, ``mjx_fast`` and ``warp`` (MuJoCo
Warp, :mod:`jsrl.envs.warp_physics`).

**Health** (violation when it fails; evaluated on the state after the step,
torso = the free-joint body, up_z = z-component of the torso's body z axis):

* car: up_z ≥ 0 (the car has not flipped past 90°) and a finite state;
* drone: up_z ≥ 0 (tilt ≤ 90°), torso height ≥ 0.1 m, and a finite state.
  Bullet-Safety-Gym's drone dies when |roll| or |pitch| exceeds 90°; with
  pitch in [−90°, 90°] (roll-pitch-yaw angles) up_z = cos(roll)·cos(pitch),
  so that is the same as up_z < 0. The height floor is jsrl's.

**Observation** ``(q[:7], qd)``: the torso's position (x, y, z) and unit
quaternion (w, x, y, z), then every generalized velocity (the free joint's
six — MuJoCo's convention: world-frame linear, body-frame angular — then
the car's two wheel speeds). The car's wheel angles are left out: its wheels
are spheres on unlimited hinges, so the dynamics do not depend on them.
Car 15 dims, drone 13.

**Reset**: torso at the XML's height (car 0.05 m, resting on its wheels;
drone 1 m), level, at rest, at xy ~ U([−0.8, 0.8]²) (Safety-Gymnasium's
Circle agent placement; for the drone jsrl's choice — Bullet-Safety-Gym
starts it on the ground in a 2–4 m annulus) with yaw ~ U(−π, π); wheel
angles 0.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf
from etils import epath

from jsrl.envs.warp_physics import WarpPipeline

__all__ = ["MJCFRobot", "RobotSpec", "SPECS", "asset_path", "up_z"]

ASSETS = epath.Path(__file__).parent / "assets"


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """Everything that distinguishes one jsrl MJCF robot from another."""

    name: str
    asset: str
    """MJCF file under ``jsrl/envs/assets``."""
    n_frames: int
    """Physics steps per env step."""
    ctrl_cost_weight: float
    """w in the task reward's ``− w·Σ u²`` on the actuator control u."""
    backends: tuple[str, ...]
    """Physics pipelines that simulate this robot correctly."""
    min_height: float | None = None
    """Torso height (m) strictly below this is unhealthy; None: not charged."""
    min_up_z: float = 0.0
    """Torso up-axis z-component strictly below this is unhealthy."""
    reset_xy: float = 0.8
    """Reset xy ~ U([−reset_xy, reset_xy]²)."""
    observed_q: int = 7
    """Leading q entries in the observation (the torso's free joint)."""

    def health_text(self) -> str:
        parts = [f"torso up-axis z-component < {self.min_up_z:g}"]
        if self.min_height is not None:
            parts.append(f"torso z < {self.min_height:g} m")
        return ", ".join(parts + ["non-finite state"])


def asset_path(spec: RobotSpec) -> epath.Path:
    return ASSETS / spec.asset


def up_z(rot: jax.Array) -> jax.Array:
    """z-component of the body z axis of unit quaternion(s) ``rot`` = (w, x, y, z)."""
    x, y = rot[..., 1], rot[..., 2]
    return 1.0 - 2.0 * (x * x + y * y)


class MJCFRobot(PipelineEnv):
    """A jsrl MJCF robot on a brax pipeline; see the module docstring."""

    def __init__(self, spec: RobotSpec, backend: str = "mjx"):
        if backend not in spec.backends:
            choices = ", ".join(spec.backends)
            raise ValueError(f"unknown backend {backend!r} for the {spec.name}; choose one of: {choices}")
        sys = mjcf.load(asset_path(spec))
        if backend == "mjx_fast":  # as jsrl.envs.locomotion's mjx_fast
            sys = sys.tree_replace({
                "opt.solver": mujoco.mjtSolver.mjSOL_NEWTON,
                "opt.disableflags": mujoco.mjtDisableBit.mjDSBL_EULERDAMP,
                "opt.iterations": 1,
                "opt.ls_iterations": 4,
            })
        pipeline = "mjx" if backend in ("mjx_fast", "warp") else backend
        super().__init__(sys=sys, backend=pipeline, n_frames=spec.n_frames)
        if backend == "warp":
            self._pipeline = WarpPipeline(sys)
        self.spec = spec
        self.name = spec.name
        mj = sys.mj_model
        if mj.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"{spec.asset}: the first joint must be the torso's free joint")
        if not np.all(mj.actuator_ctrllimited == 1):
            raise ValueError(f"{spec.asset}: every actuator needs a ctrlrange")
        # From the MuJoCo model: brax's own actuator table drops site actuators.
        ctrl_range = np.asarray(mj.actuator_ctrlrange, np.float32)
        self._ctrl_lo = jnp.asarray(ctrl_range[:, 0])
        self._ctrl_hi = jnp.asarray(ctrl_range[:, 1])

    @property
    def observation_size(self) -> int:
        return self.spec.observed_q + self.sys.qd_size()

    def health_terms(self, pipeline_state) -> dict[str, jax.Array]:
        """``up_z`` and ``torso_height`` (float32) of the torso in ``pipeline_state``."""
        return dict(
            up_z=jnp.asarray(up_z(pipeline_state.x.rot[0]), jnp.float32),
            torso_height=jnp.asarray(pipeline_state.x.pos[0, 2], jnp.float32),
        )

    def healthy(self, pipeline_state) -> jax.Array:
        """The health rule of the module docstring, as a bool."""
        s, t = self.spec, self.health_terms(pipeline_state)
        finite = jnp.all(jnp.isfinite(pipeline_state.q)) & jnp.all(jnp.isfinite(pipeline_state.qd))
        ok = finite & (t["up_z"] >= s.min_up_z)
        if s.min_height is not None:
            ok &= t["torso_height"] >= s.min_height
        return ok

    def control(self, action: jax.Array) -> jax.Array:
        """Action in [−1, 1] mapped affinely onto each actuator's ctrlrange."""
        a = jnp.clip(action, -1.0, 1.0)
        return self._ctrl_lo + (a + 1.0) * 0.5 * (self._ctrl_hi - self._ctrl_lo)

    def observe(self, pipeline_state) -> jax.Array:
        return jnp.concatenate([pipeline_state.q[: self.spec.observed_q], pipeline_state.qd])

    def reset(self, rng: jax.Array) -> State:
        k_xy, k_yaw = jax.random.split(rng)
        lim = self.spec.reset_xy
        xy = jax.random.uniform(k_xy, (2,), minval=-lim, maxval=lim)
        yaw = jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
        quat = jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])
        q = self.sys.init_q.at[:2].set(xy).at[3:7].set(quat)
        ps = self.pipeline_init(q, jnp.zeros(self.sys.qd_size()))
        zero = jnp.zeros(())
        return State(ps, self.observe(ps), zero, zero, {}, {})

    def step(self, state: State, action: jax.Array) -> State:
        raise NotImplementedError("a robot has no task of its own: use jsrl.envs.circle.CircleTask")


SPECS: dict[str, RobotSpec] = {
    s.name: s
    for s in (
        RobotSpec(name="car", asset="car.xml", n_frames=2, ctrl_cost_weight=0.0,
                  backends=("mjx", "mjx_fast", "generalized")),  # warp: see docs/backends.md
        RobotSpec(name="drone", asset="drone.xml", n_frames=2, ctrl_cost_weight=0.0,
                  backends=("mjx", "mjx_fast", "warp"), min_height=0.1),
    )
}
