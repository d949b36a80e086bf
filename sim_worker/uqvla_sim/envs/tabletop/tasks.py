"""Task catalog of the tabletop suite: instructions, paraphrases, skill, objects, split."""

from __future__ import annotations

from dataclasses import dataclass

from uqvla_sim.env_api import TaskSpec

SUITE = "tabletop"

NAMES = {
    "red_cube": "red cube",
    "green_cube": "green cube",
    "blue_cube": "blue cube",
    "can": "soda can",
}


@dataclass(frozen=True)
class TabletopTask:
    spec: TaskSpec
    obj: str  # the manipulated object
    target: str | None  # "bin", "plate", "region", another cube, or None (lift)


def _instructions(skill: str, obj: str, target: str | None) -> tuple[str, ...]:
    o = NAMES[obj]
    if skill == "pick_lift":
        return (
            f"pick up the {o}",
            f"lift the {o} off the table",
            f"grab the {o} and raise it",
            f"pick the {o} up from the table",
            f"raise the {o} into the air",
        )
    if skill == "pick_place":
        return (
            f"put the {o} in the bin",
            f"place the {o} into the bin",
            f"drop the {o} in the brown bin",
            f"move the {o} into the box",
            f"pick up the {o} and put it in the bin",
        )
    if skill == "place_on_plate":
        return (
            f"put the {o} on the plate",
            f"place the {o} onto the plate",
            f"set the {o} down on the white plate",
            f"move the {o} onto the plate",
            f"pick up the {o} and put it on the plate",
        )
    if skill == "stack":
        t = NAMES[str(target)]
        return (
            f"stack the {o} on the {t}",
            f"put the {o} on top of the {t}",
            f"place the {o} onto the {t}",
            f"pick up the {o} and stack it on the {t}",
            f"set the {o} on the {t}",
        )
    if skill == "push":
        return (
            f"push the {o} onto the yellow square",
            f"slide the {o} to the yellow area",
            f"push the {o} into the yellow region",
            f"nudge the {o} over to the yellow square",
            f"move the {o} onto the yellow square without lifting it",
        )
    if skill == "place_in_region":
        return (
            f"put the {o} on the yellow square",
            f"place the {o} onto the yellow area",
            f"pick up the {o} and set it on the yellow square",
            f"move the {o} to the yellow region",
            f"drop the {o} on the yellow square",
        )
    raise ValueError(f"skill: unknown skill {skill!r}")


MAX_STEPS = {
    "pick_lift": 200,
    "pick_place": 300,
    "place_on_plate": 300,
    "stack": 300,
    "push": 400,
    "place_in_region": 300,
}


def _task(name: str, skill: str, obj: str, target: str | None, split: str) -> TabletopTask:
    texts = _instructions(skill, obj, target)
    spec = TaskSpec(
        task_id=f"{SUITE}/{name}",
        instruction=texts[0],
        paraphrases=texts[1:],
        skill=skill,
        max_steps=MAX_STEPS[skill],
        num_init_states=50,
        suite=SUITE,
        split=split,
    )
    return TabletopTask(spec=spec, obj=obj, target=target)


TASKS: tuple[TabletopTask, ...] = (
    # ---- target tasks (LIBERO-10 in spirit: the ones acquisition is evaluated on) ----
    _task("lift_red_cube", "pick_lift", "red_cube", None, "target"),
    _task("lift_can", "pick_lift", "can", None, "target"),
    _task("red_cube_in_bin", "pick_place", "red_cube", "bin", "target"),
    _task("can_in_bin", "pick_place", "can", "bin", "target"),
    _task("stack_red_on_green", "stack", "red_cube", "green_cube", "target"),
    _task("stack_blue_on_red", "stack", "blue_cube", "red_cube", "target"),
    _task("push_green_to_square", "push", "green_cube", "region", "target"),
    _task("push_blue_to_square", "push", "blue_cube", "region", "target"),
    _task("red_cube_on_plate", "place_on_plate", "red_cube", "plate", "target"),
    _task("can_on_plate", "place_on_plate", "can", "plate", "target"),
    # ---- pretraining tasks: same scene, other objects / targets / one extra skill ----
    _task("lift_green_cube", "pick_lift", "green_cube", None, "pretrain"),
    _task("lift_blue_cube", "pick_lift", "blue_cube", None, "pretrain"),
    _task("green_cube_in_bin", "pick_place", "green_cube", "bin", "pretrain"),
    _task("blue_cube_in_bin", "pick_place", "blue_cube", "bin", "pretrain"),
    _task("stack_green_on_blue", "stack", "green_cube", "blue_cube", "pretrain"),
    _task("stack_red_on_blue", "stack", "red_cube", "blue_cube", "pretrain"),
    _task("push_red_to_square", "push", "red_cube", "region", "pretrain"),
    _task("green_cube_on_plate", "place_on_plate", "green_cube", "plate", "pretrain"),
    _task("blue_cube_on_plate", "place_on_plate", "blue_cube", "plate", "pretrain"),
    _task("red_cube_on_square", "place_in_region", "red_cube", "region", "pretrain"),
    _task("can_on_square", "place_in_region", "can", "region", "pretrain"),
)

BY_ID = {t.spec.task_id: t for t in TASKS}
