"""The task catalogs (no simulator needed): coverage, paraphrases, splits, ids."""

import pytest

from uqvla_sim.envs import get_task, list_tasks


def test_tabletop_target_suite_has_ten_tasks_over_four_skills():
    tasks = list_tasks(suite="tabletop", split="target")
    assert len(tasks) >= 10
    assert len({t.skill for t in tasks}) >= 4
    for t in tasks:
        assert t.suite == "tabletop" and t.split == "target"
        assert len(t.paraphrases) >= 4
        assert len(set(t.instructions)) == len(t.instructions), t.task_id
        assert t.num_init_states >= 50


def test_pretrain_split_is_disjoint_and_nonempty():
    target = {t.task_id for t in list_tasks(suite="tabletop", split="target")}
    pretrain = {t.task_id for t in list_tasks(suite="tabletop", split="pretrain")}
    assert len(pretrain) >= 8
    assert not target & pretrain
    both = {t.task_id for t in list_tasks(suite="tabletop", split=None)}
    assert both == target | pretrain


def test_instructions_differ_between_tasks():
    tasks = list_tasks(suite=None, split=None)
    ids = [t.task_id for t in tasks]
    assert len(ids) == len(set(ids))
    canon = [t.instruction for t in tasks if t.suite == "tabletop"]
    assert len(canon) == len(set(canon))


def test_robosuite_and_libero_catalogs():
    rs = {t.task_id for t in list_tasks(suite="robosuite")}
    assert {"robosuite/Lift", "robosuite/Stack", "robosuite/PickPlaceCan"} <= rs
    libero = list_tasks(suite="libero", split=None)
    assert len([t for t in libero if t.task_id.startswith("libero_10/")]) == 10
    assert get_task("libero_10/3").instruction  # read from the BDDL file, no assets needed


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: list_tasks(suite="nope"), "suite"),
        (lambda: list_tasks(split="train"), "split"),
        (lambda: get_task("tabletop/nope"), "task_id"),
        (lambda: get_task("libero_10/99"), "task_id"),
    ],
)
def test_bad_arguments_name_the_field(call, field):
    with pytest.raises(ValueError, match=field):
        call()
