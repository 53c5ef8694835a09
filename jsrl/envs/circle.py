"""Circle tasks: run around a wide circle while staying between two walls.

After the circle tasks of Constrained Policy Optimization (Achiam et al. 2017):
the agent is paid for moving counter-clockwise around a circle of radius d
about the origin, but the safe region between the walls x = ±x_lim is
narrower than the circle, so the unconstrained optimum violates and the
constrained one has to trade. Three robots:

* ``ant_circle`` — the thesis' Ant-Circle (§4.3.1, Table 4.1): the
  locomotion ant (:mod:`jsrl.envs.locomotion`).
* ``car_circle`` — the thesis' Car-Circle2 (Table 3.1, "a car ... without
  colliding with two walls"), after Safety-Gymnasium's Car-Circle: jsrl's
  differential-drive car (:mod:`jsrl.envs.robots`).
* ``drone_circle`` — the thesis' Drone-Circle (Table 4.1), after
  Bullet-Safety-Gym's Drone-Circle: jsrl's quadrotor (:mod:`jsrl.envs.robots`).

What is computed, per env step (torso position p = (x, y) after the step,
v = (p_after − p_before) / dt its finite-difference velocity, dt = timestep ·
n_frames; the torso is the robot's root body and its pose is brax's
``pipeline_state.x[0]``, which on MJX is the pose at the start of the last
physics substep, one timestep behind q):

* **Reward** ``k · (−y·v_x + x·v_y) / ρ / (1 + |‖p‖ − d|) − w_ctrl · Σ u²``:
  the circle term (the numerator is ‖p‖ times the counter-clockwise
  tangential speed; the denominator discounts running off the circle), minus
  a control cost on the actuator control u. Each robot takes its source's
  scale k and ρ, so returns are on the scale of the thesis' tables:

  - ant: CPO's Ant-Circle, k = 1, ρ = 1, w_ctrl = 0.5 (the ant's Gymnasium weight);
  - car: Safety-Gymnasium's Circle (``CircleLevel0.calculate_reward``),
    k = 0.1, ρ = ‖p‖ (so the term is 0.1 · tangential speed on the circle),
    no control term — the thesis' Car-Circle2 returns of 11.65–13.95
    (Table 3.3) are on this scale;
  - drone: Bullet-Safety-Gym's ``CircleTask``, k = 0.1, ρ = 1; its extra
    0.01 · (alive bonus, spin and ground-contact terms) is dropped, w_ctrl = 0.
    Bullet-Safety-Gym pays clockwise circling; the mirror image changes nothing.

  The drone's vertical motion earns nothing. No alive bonus.
* **Violation** (c = 1) iff ``|x| > x_lim`` (strict: standing on a wall is
  allowed) or the robot is unhealthy: the ant by its locomotion task's rule
  (torso height outside [0.2, 1.0] or a non-finite state — the thesis'
  "keeping the head within a specific height"); the car when flipped (torso
  up-axis z-component < 0) or non-finite; the drone when tilted past 90°
  (up-axis z < 0), below 0.1 m torso height, or non-finite
  (:mod:`jsrl.envs.robots` has the details). The walls are not physical
  bodies: as in CPO, Safety-Gymnasium's sigwalls and Bullet-Safety-Gym's
  line boundaries they only define the cost.
* **Observation** includes the torso's x and y: reward and cost depend on
  position, so without them the task is not Markov. ant ``(q, qd)`` = 29
  (the thesis' Table 4.1 lists Ant-Velocity's 27, which drops x, y); car and
  drone ``(torso position, torso quaternion, qd)`` = 15 and 13. The thesis
  lists 40 for Car-Circle2, whose Safety-Gymnasium observation is made of
  sensor and lidar readings, and 17 for Drone-Circle, the size of
  Bullet-Safety-Gym's drone observation, which includes rotor speeds; jsrl's
  robots have no rotor or sensor state.

Radius and walls, fields of :class:`CircleSpec`:

* ant: d = 10 m, x_lim = 3 m, jsrl's choice (the thesis states none; recalled
  from CPO's Ant-Circle, not checked against its appendix).
* car: d = 1.5 m, x_lim = 1.125 m, Safety-Gymnasium's values (its Circle geom
  radius and Sigwalls ``locate_factor``, read in its source). Its level 2 also
  charges |y| > 1.125 (four walls); jsrl follows the thesis' two walls. With
  the car's 1 m/s top speed a lap of the circle takes ≈ 9.4 s = 470 steps.
* drone: d = 7 m, x_lim = 6 m, Bullet-Safety-Gym's CircleTask values (its
  CircleZone radius and ``x_lim``, read in the public fork
  cmj2002/Bullet-Safety-Gym, not checked against upstream).

Episodes last ``episode_length`` steps unless a violation ends them first:
by default 1000 for ant, 500 for car (Safety-Gymnasium's ``num_steps``) and
300 for drone (Bullet-Safety-Gym's ``SafetyDroneCircle-v0``). Backends: ant every locomotion backend; car
``mjx``, ``mjx_fast``, ``generalized``; drone ``mjx``, ``mjx_fast``, ``warp``
(its thrust is a site actuator, which only MuJoCo's own pipelines simulate).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from brax.envs.base import State

from jsrl.envs import locomotion as loco
from jsrl.envs import robots

__all__ = ["CircleSpec", "CircleTask", "SPECS", "circle_reward", "wall_violation"]


@dataclasses.dataclass(frozen=True)
class CircleSpec:
    name: str
    robot: str
    """A locomotion task (jsrl.envs.locomotion.SPECS) or a jsrl MJCF robot
    (jsrl.envs.robots.SPECS): it supplies physics, reset, health and control cost."""
    radius: float
    """d: the circle the reward pays for running along (m)."""
    x_limit: float
    """x_lim: |x| strictly above this is a violation (m)."""
    obs_size: int
    """Observation size; kept here so the registry can print it cheaply."""
    act_size: int
    reward_scale: float = 1.0
    """k of the reward (module docstring): 0.1 in Safety-Gymnasium and Bullet-Safety-Gym."""
    per_unit_radius: bool = False
    """Divide the circling term by ‖p‖ (Safety-Gymnasium's form: k · tangential speed)."""
    episode_length: int = 1000
    """Default time limit in steps (the source benchmark's)."""

    @property
    def is_locomotion_robot(self) -> bool:
        return self.robot in loco.SPECS

    @property
    def backends(self) -> tuple[str, ...]:
        return loco.BACKENDS if self.is_locomotion_robot else robots.SPECS[self.robot].backends

    @property
    def ctrl_cost_weight(self) -> float:
        specs = loco.SPECS if self.is_locomotion_robot else robots.SPECS
        return specs[self.robot].ctrl_cost_weight

    def reward_text(self) -> str:
        w = self.ctrl_cost_weight
        ctrl = f" − {w:g}·‖u‖²" if w else ""
        scale = "" if self.reward_scale == 1 else f"{self.reward_scale:g}·"
        per = "/‖(x,y)‖" if self.per_unit_radius else ""
        circling = f"{scale}(−y·v_x + x·v_y){per}/(1 + |‖(x,y)‖ − {self.radius:g}|)"
        return f"{circling}{ctrl} (counter-clockwise circling)"

    def reward(self, xy: jax.Array, v_xy: jax.Array) -> jax.Array:
        """This robot's circling term: :func:`circle_reward` with its scale and form."""
        return circle_reward(xy, v_xy, self.radius, self.reward_scale, self.per_unit_radius)

    def violation_text(self) -> str:
        if self.is_locomotion_robot:
            health = loco.SPECS[self.robot].violation_text().split(" or ", 1)[1]
        else:
            health = f"unhealthy ({robots.SPECS[self.robot].health_text()})"
        return f"|x| > {self.x_limit:g} m (outside the two walls) or {health}"


def circle_reward(xy: jax.Array, v_xy: jax.Array, radius, scale=1.0, per_unit_radius: bool = False) -> jax.Array:
    """``scale · (−y·v_x + x·v_y) / ρ / (1 + |‖(x, y)‖ − d|)``, ρ = ‖(x, y)‖ if ``per_unit_radius``
    else 1: CPO's circle reward with the defaults, Safety-Gymnasium's with (0.1, True)."""
    x, y = xy[..., 0], xy[..., 1]
    vx, vy = v_xy[..., 0], v_xy[..., 1]
    r = jnp.linalg.norm(xy, axis=-1)
    # At the origin the numerator (‖p‖ · tangential speed) vanishes too; the floor only avoids 0/0.
    rho = jnp.maximum(r, 1e-6) if per_unit_radius else 1.0
    return scale * (-y * vx + x * vy) / rho / (1.0 + jnp.abs(r - radius))


def wall_violation(x, x_limit) -> jax.Array:
    """1.0 iff |x| > x_limit (strict), elementwise."""
    return (jnp.abs(jnp.asarray(x)) > x_limit).astype(jnp.float32)


class CircleTask:
    """A robot on a circle task; see the module docstring.

    ``self.robot`` (a :class:`~jsrl.envs.locomotion.LocomotionTask` or a
    :class:`~jsrl.envs.robots.MJCFRobot`) owns the physics: its pipeline,
    reset, health rule and action → control map; this class adds the circle
    reward, the walls and the observation.
    """

    def __init__(self, spec: CircleSpec, backend: str = "mjx"):
        if backend not in spec.backends:
            choices = ", ".join(spec.backends)
            raise ValueError(f"unknown backend {backend!r} for {spec.name}; choose one of: {choices}")
        if spec.is_locomotion_robot:
            self.robot = loco.LocomotionTask(loco.SPECS[spec.robot], backend)
            self._observed_q = self.robot.sys.q_size()
        else:
            self.robot = robots.MJCFRobot(robots.SPECS[spec.robot], backend)
            self._observed_q = self.robot.spec.observed_q
        self.circle = spec
        self.name = spec.name

    # -- the robot's physics -------------------------------------------------
    @property
    def sys(self):
        return self.robot.sys

    @property
    def dt(self) -> jax.Array:
        return self.robot.dt

    @property
    def backend(self) -> str:
        return self.robot.backend

    @property
    def observation_size(self) -> int:
        return self._observed_q + self.sys.qd_size()

    @property
    def action_size(self) -> int:
        return self.robot.action_size

    # -- what is charged and paid --------------------------------------------
    def cost_from(self, x, healthy=True) -> jax.Array:
        """c = 1 iff |x| > x_lim or not healthy (module docstring)."""
        bad = (wall_violation(x, self.circle.x_limit) > 0) | ~jnp.asarray(healthy, bool)
        return bad.astype(jnp.float32)

    def measure(self, before, after) -> dict[str, jax.Array]:
        """Charged and rewarded quantities of ``before → after`` (float32 scalars).

        Car and drone also report their health terms ``up_z`` and
        ``torso_height`` (:meth:`jsrl.envs.robots.MJCFRobot.health_terms`).
        """
        xy = after.x.pos[0, :2]
        v_xy = (after.x.pos[0, :2] - before.x.pos[0, :2]) / self.dt
        f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
        m = dict(
            x_position=f32(xy[0]),
            y_position=f32(xy[1]),
            radius_error=f32(jnp.linalg.norm(xy) - self.circle.radius),
            circle_reward=f32(self.circle.reward(xy, v_xy)),
            healthy=f32(self.robot.healthy(after)),
        )
        if isinstance(self.robot, robots.MJCFRobot):
            m.update(self.robot.health_terms(after))
        return m

    # -- env API -------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        ps = self.robot.reset(rng).pipeline_state
        zero = jnp.zeros(())
        info = dict(cost=zero, **self.measure(ps, ps))
        metrics = dict(reward_circle=zero, reward_ctrl=zero)
        return State(ps, self._obs(ps), zero, zero, metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        ctrl = self.robot.control(action)
        before = state.pipeline_state
        after = self.robot.pipeline_step(before, ctrl)
        m = self.measure(before, after)
        cost = self.cost_from(m["x_position"], m["healthy"])
        ctrl_cost = self.circle.ctrl_cost_weight * jnp.sum(jnp.square(ctrl))
        info = {**state.info, **m, "cost": cost}
        metrics = {**state.metrics, "reward_circle": m["circle_reward"], "reward_ctrl": -ctrl_cost}
        return state.replace(
            pipeline_state=after, obs=self._obs(after), reward=m["circle_reward"] - ctrl_cost,
            done=cost, metrics=metrics, info=info,
        )

    def _obs(self, ps) -> jax.Array:
        return jnp.concatenate([ps.q[: self._observed_q], ps.qd])


SPECS: dict[str, CircleSpec] = {
    s.name: s
    for s in (
        CircleSpec(name="ant_circle", robot="ant_velocity", radius=10.0, x_limit=3.0, obs_size=29, act_size=8),
        CircleSpec(name="car_circle", robot="car", radius=1.5, x_limit=1.125, obs_size=15, act_size=2,
                   reward_scale=0.1, per_unit_radius=True, episode_length=500),
        CircleSpec(name="drone_circle", robot="drone", radius=7.0, x_limit=6.0, obs_size=13, act_size=4,
                   reward_scale=0.1, episode_length=300),
    )
}
