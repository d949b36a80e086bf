"""robosuite 1.4's control step with one full `mj_forward` per physics substep instead of three.

(And, for OSC arms, the 24 in-between substeps without robosuite's Python around the math:
`robosuite_osc_substep`.)

`MujocoEnv.step` runs, for each of its 25 substeps (20 Hz control, 2 ms physics):
`sim.forward()`, the robot's controller (whose `update()` calls `sim.forward()` again before it
reads the Jacobians and the mass matrix), then `sim.step()`, i.e. `mj_step`, which runs a third
`mj_forward` before it integrates. All three forwards see the same qpos/qvel; only the actuator
stage onwards depends on the new `ctrl`. So: forward once (the controller's own, or ours when
the controller will not forward), write the controls, then `mj_step2` (actuation, acceleration,
constraints, acceleration sensors, integration). `mj_forward` leaves no state behind it that a
later call reads (warm starts are saved by the integrator, not by the forward), so the result
is bit-identical to `env.step`: `tests/sim/test_sim_robosuite_stepping.py` compares full states
and derived quantities step by step. Per control step, `docs/benchmarks.md` ("Physics step")
gives the measured speed of each mode of `UQVLA_PHYSICS_STEP`.

Used only where it is provably the same: the env's class keeps robosuite's `MujocoEnv.step`,
no viewer is attached, and the integrator is one `mj_step2` implements (RK4 is not: `mj_step2`
would fall back to Euler). Anything else takes `env.step`.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import mujoco
import numpy as np

from uqvla_sim.envs.robosuite_osc_substep import (
    arms_of,
    osc_plan,
    osc_policy_step,
    osc_pre_action,
    supports_osc_substep,
)

# Which implementation `step_control` runs; all three give the same states bit for bit, so this
# is a benchmark switch, not a setting of a study (it changes no number). `robosuite`: its own
# `env.step`; `one-forward`: one `mj_forward` per substep; `osc-numpy`: the OSC arms' in-between
# substeps through `robosuite_osc_substep`'s numpy path as well; `osc` (the default): through its
# compiled kernel, once checked against the numpy path, for the policy steps too. Read once per
# env, in the env's process.
PHYSICS_STEP_ENV = "UQVLA_PHYSICS_STEP"
PHYSICS_STEPS = ("robosuite", "one-forward", "osc-numpy", "osc")


def physics_step_mode() -> str:
    mode = os.environ.get(PHYSICS_STEP_ENV, "osc")
    if mode not in PHYSICS_STEPS:
        raise ValueError(f"{PHYSICS_STEP_ENV}={mode!r}: expected one of {', '.join(PHYSICS_STEPS)}")
    return mode


def _supports_fast_step(env: Any) -> bool:
    from robosuite.environments.base import MujocoEnv

    return (
        _effective_step(type(env)) is MujocoEnv.step
        and getattr(env, "viewer", None) is None
        and int(env.sim.model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4)
        and all(hasattr(r.controller, "new_update") for r in env.robots)
    )


def _effective_step(cls: type) -> Any:
    """``cls.step``, with LIBERO's ``BDDLBaseDomain.step`` read as ``MujocoEnv.step``.

    LIBERO's override only reshapes 4-D OSC_POSITION actions (``step_control`` hands any action
    of another length to ``env.step``) and recomputes ``done``, which nothing here reads.
    LIBERO is looked up in sys.modules, never imported here: importing it unconfigured asks for
    a dataset folder on stdin (the LIBERO backend configures it before it builds envs).
    """
    step = getattr(cls, "step", None)
    bddl = sys.modules.get("libero.libero.envs.bddl_base_domain")
    if bddl is not None and step is bddl.BDDLBaseDomain.step:
        from robosuite.environments.base import MujocoEnv

        return MujocoEnv.step
    return step


def step_control(env: Any, action: np.ndarray) -> None:
    """One control step of robosuite env `env` (its returned observation dict is not built).

    Observables are still updated every substep and `_post_action` still runs (rewards,
    LIBERO's object-state tracking), exactly as in `MujocoEnv.step`.
    """
    fast = getattr(env, "_uqvla_fast_step", None)
    if fast is None:
        mode = physics_step_mode()
        fast = mode != "robosuite" and _supports_fast_step(env)
        env._uqvla_fast_step = fast
        env._uqvla_osc = fast and mode.startswith("osc") and supports_osc_substep(env)
        env._uqvla_fused = mode == "osc"
    if not fast or getattr(env, "action_dim", len(action)) != len(action):
        env.step(action)
        return
    if env.done:
        raise ValueError("executing action in terminated episode")
    env.timestep += 1
    model, data = env.sim.model._model, env.sim.data._data
    controllers = [robot.controller for robot in env.robots]
    osc_arms = None
    if env._uqvla_osc:
        cached = getattr(env, "_uqvla_osc_arms", None)
        osc_arms = env._uqvla_osc_arms = arms_of(env, cached, fused=env._uqvla_fused)
    policy_step, plan = True, None
    for _ in range(int(env.control_timestep / env.model_timestep)):
        if not all(c.new_update for c in controllers):
            # A controller skips its own forward right after an update (a policy step straight
            # after a reset): do the env's forward, as MujocoEnv.step does every substep.
            mujoco.mj_forward(model, data)
        if osc_arms is not None and not policy_step:
            if plan is None:  # after the policy step, which set the controllers' goals
                plan = osc_plan(env, osc_arms, action)
            osc_pre_action(env, osc_arms, plan)
        elif osc_arms is None or (plan := osc_policy_step(env, osc_arms, action)) is None:
            env._pre_action(action, policy_step)
        mujoco.mj_step2(model, data)
        env._update_observables()
        policy_step = False
    env.cur_time += env.control_timestep
    env._post_action(action)
