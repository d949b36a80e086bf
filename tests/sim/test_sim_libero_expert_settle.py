"""LIBERO-10's LIVING_ROOM_SCENE2 init states put the milk carton 2.7 cm into the table: it is
thrown up at the first steps and lands ~15 steps later. The expert must plan its first pick
from the scene at rest, not from a carton in mid-air (a plan made at step 0 came down on it).
One env build and ~20 steps, no episode."""

from __future__ import annotations

import numpy as np
import pytest

from uqvla_sim.envs import make_env

pytestmark = [pytest.mark.sim, pytest.mark.libero]


def test_the_first_pick_is_planned_once_the_thrown_milk_carton_has_landed(libero_assets):
    env = make_env("libero_10/1", render=False)
    try:
        env.reset(0, expert_seed=0)
        milk = env.sim.model.body_name2id(env.env.objects_dict["milk_1"].root_body)
        assert env.sim.data.body_xpos[milk][2] > 0.6  # in the air after LeRobot's settle
        env.expert_action()
        expert = env._expert
        waited = 0
        while expert._index == 0:  # the first part: waiting for the scene to rest
            env.step(env.expert_action())
            waited += 1
            assert waited <= 40
        assert waited >= 3  # it did wait: the carton needs several steps to land
        z_planned = float(env.sim.data.body_xpos[milk][2])
        assert z_planned < 0.52  # on the table (its origin rests at 0.507)
        assert expert._current is not None and expert._current.phase_name != "settle"
        for _ in range(3):  # and it stays there: the scene was at rest
            env.step(np.zeros(7))
        assert abs(float(env.sim.data.body_xpos[milk][2]) - z_planned) < 0.003
    finally:
        env.close()
