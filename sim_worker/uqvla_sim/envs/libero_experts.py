"""Scripted experts for real LIBERO tasks, planned from the BDDL goal and privileged sim state.

Each goal predicate becomes a primitive built from the shared phase builders of
`uqvla_sim.envs.experts` (pick_phases / place_phases followed by WaypointExpert):

- `(In obj <container>_contain_region)`: pick obj, carry above the region's site, drop from
  above (aiming at the container body pushes the container away);
- `(On obj <object>)` / `(On obj <region>)`: pick obj, lower it onto the target's top (or the
  region site) and release just above it.

Grasps use per-object offsets: bowls are pinched at the rim (their centre is empty), flat
boxes lower than round cans. Predicates without a primitive yet (Open / Close / Turnon, i.e.
drawers, microwave doors, stove knobs) raise `NoLiberoExpert`, naming the predicate and the fix.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uqvla_sim.envs.experts import (
    CLOSE,
    OPEN,
    Phase,
    RobotView,
    WaypointExpert,
    draw_grasp_plan,
    draw_place_plan,
    hold_action,
    pick_phases,
    place_phases,
)
from uqvla_sim.envs.geometry import yaw_of_wxyz
from uqvla_sim.envs.libero_clearance import (
    FINGER_BELOW_GRIP,
    Box,
    best_grasp_shift,
    closing_axis,
    container_slots,
    flat_grip_z,
    height_over_path,
    pick_slot,
)


class NoLiberoExpert(NotImplementedError):
    """The task's goal needs a primitive the LIBERO experts do not have."""


@dataclass(frozen=True)
class GraspSpec:
    """Where to grasp an object, relative to its body origin (world-aligned offsets)."""

    offset_xy: tuple[float, float] = (0.0, 0.0)
    dz: float = 0.01  # grip-site height above the body origin
    min_clearance: float = 0.018  # ... but at least this high above the surface it rests on
    yaw_from_body: bool = True  # align the fingers with the object's faces


DEFAULT_GRASP = GraspSpec()
# Object name prefixes (BDDL object names without the _<n> suffix).
GRASPS: dict[str, GraspSpec] = {
    # The bowl's origin is at its base: pinch the wall 1.5 cm up, 4.5 cm off centre.
    "akita_black_bowl": GraspSpec(offset_xy=(0.0, 0.045), dz=0.015, yaw_from_body=False),
    "white_bowl": GraspSpec(offset_xy=(0.0, 0.045), dz=0.015, yaw_from_body=False),
    "glazed_rim_porcelain_ramekin": GraspSpec(offset_xy=(0.0, 0.03), dz=0.015, yaw_from_body=False),
}


# Keep the grasp point this far inside the object's ends when sliding it along the long side.
GRASP_SHIFT_MARGIN = 0.02
# The fingers pass this far above whatever they go over (grip site height above its top).
CLEAR_ABOVE = FINGER_BELOW_GRIP + 0.02
# Slot centres in a shared container region stay this far inside its edges.
SLOT_MARGIN = 0.028


def _kind(name: str) -> str:
    return name.rsplit("_", 1)[0] if name.rsplit("_", 1)[-1].isdigit() else name


class LiberoScene:
    """Privileged views of a LiberoEnv's sim: body poses, region sites, resting heights."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.inner = env.env
        self.sim = env.sim

    def _obj(self, name: str) -> Any:
        obj = self.inner.objects_dict.get(name) or self.inner.fixtures_dict.get(name)
        if obj is None:
            raise NoLiberoExpert(f"{self.env.task.task_id}: goal names unknown object {name!r}")
        return obj

    def body_id(self, name: str) -> int:
        return self.sim.model.body_name2id(self._obj(name).root_body)

    def pos(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.body_xpos[self.body_id(name)])

    def quat_wxyz(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.body_xquat[self.body_id(name)])

    def is_region(self, name: str) -> bool:
        return name in self.inner.object_sites_dict

    def site_pos(self, region: str) -> np.ndarray:
        site = self.inner.object_sites_dict[region]
        return np.array(self.sim.data.get_site_xpos(site.name))

    def bottom_z(self, name: str) -> float:
        obj = self._obj(name)
        return float(self.pos(name)[2] + np.asarray(obj.bottom_offset)[2])

    def top_z(self, name: str) -> float:
        obj = self._obj(name)
        return float(self.pos(name)[2] + np.asarray(obj.top_offset)[2])

    def box(self, name: str) -> Box:
        """World xy AABB and top of the object's collision geoms (LIBERO's top/bottom offsets
        are generic defaults: a 14 cm basket's says 4 cm)."""
        lo, hi = self.extent(name)
        return Box(centre=(lo[:2] + hi[:2]) / 2, half=(hi[:2] - lo[:2]) / 2, top=float(hi[2]))

    def extent(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.sim.model, self.sim.data
        root = self.body_id(name)
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for g in range(m.ngeom):
            if m.body_rootid[m.geom_bodyid[g]] != root:
                continue
            if not (m.geom_contype[g] or m.geom_conaffinity[g]):
                continue  # visual meshes
            aabb = np.array(m.geom_aabb[g])
            local = corners * aabb[3:] + aabb[:3]
            world = local @ np.array(d.geom_xmat[g]).reshape(3, 3).T + np.array(d.geom_xpos[g])
            lo, hi = np.minimum(lo, world.min(0)), np.maximum(hi, world.max(0))
        if not np.all(np.isfinite(lo)):
            p = self.pos(name)
            return p, p
        return lo, hi

    def other_boxes(self, *exclude: str) -> list[Box]:
        """The movable objects other than `exclude` (fixtures such as the table are left out)."""
        return [self.box(n) for n in self.inner.objects_dict if n not in exclude]

    def eef_pos(self) -> np.ndarray:
        return np.array(self.env.robot_view().eef_pos)

    def contains(self, region: str, name: str) -> bool:
        """LIBERO's own containment test (the region site's box) for `name`."""
        states = self.inner.object_states_dict
        return bool(states[region].check_contain(states[name]))

    def region_half_xy(self, region: str) -> np.ndarray:
        site = self.inner.object_sites_dict[region]
        mat = np.array(self.sim.data.get_site_xmat(site.name))
        return np.abs(mat @ np.asarray(site.size, dtype=np.float64))[:2]

    def grasping(self, name: str) -> bool:
        robot = self.inner.robots[0]
        return bool(self.inner._check_grasp(gripper=robot.gripper, object_geoms=self._obj(name)))


def _yaw_near_zero(yaw: float) -> float:
    """Of the four yaws that align the fingers with a box's faces, the one needing least wrist
    rotation from the hand's rest heading."""
    return float((yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


def pick_and_place(
    scene: LiberoScene,
    obj: str,
    target: str,
    relation: str,
    rng: np.random.Generator,
    *,
    fellow_objects: int = 1,
) -> WaypointExpert:
    """Pick `obj` and put it in / on `target`. `fellow_objects`: how many goal objects go into
    the same container region (each then gets its own slot there)."""
    spec = GRASPS.get(_kind(obj), DEFAULT_GRASP)
    z0 = scene.pos(obj)[2]
    # LIBERO's bottom offsets are generic defaults (bowls: 6 cm below an origin that sits on
    # the table), so only trust them to within the object's own origin.
    rest_z = min(scene.bottom_z(obj), z0)
    rest_z = max(rest_z, z0 - 0.06)
    grasp_height = max(spec.dz + (z0 - rest_z), spec.min_clearance)  # grip site above rest_z
    # A flat box (butter, cream cheese: 1.7 cm) would be gripped at its very top by the rule
    # above: grip it below its real top (from its geoms), as low as the fingertips allow.
    lo, hi = scene.extent(obj)
    grip_z = flat_grip_z(rest_z + grasp_height, lo[2], hi[2])
    grasp_height = grip_z - rest_z
    offset = np.array(spec.offset_xy)
    others = scene.other_boxes(obj)

    def body_yaw() -> float:
        return _yaw_near_zero(yaw_of_wxyz(scene.quat_wxyz(obj)))

    if spec.yaw_from_body and not offset.any():
        # Next to a tall neighbour (the milk carton beside the cream cheese) the open fingers
        # come down on it: slide the grasp along the object's long side, away from it.
        box = scene.box(obj)
        a = closing_axis(body_yaw())
        along = float(np.abs(np.array([-a[1], a[0]])) @ box.half)
        centre = scene.pos(obj)[:2]
        offset = best_grasp_shift(centre, body_yaw(), along - GRASP_SHIFT_MARGIN, others) * (
            np.array([-a[1], a[0]])
        )

    def obj_pos() -> np.ndarray:
        p = scene.pos(obj)
        return np.array([p[0] + offset[0], p[1] + offset[1], p[2]])

    def grasp_z() -> float:
        return scene.pos(obj)[2] - (z0 - rest_z) + grasp_height

    def yaw() -> float:
        if not spec.yaw_from_body:
            return 0.0
        return body_yaw()

    def lifted() -> bool:
        return scene.pos(obj)[2] > z0 + 0.03

    def holding() -> bool:
        return scene.pos(obj)[2] > rest_z + (z0 - rest_z) + 0.01 or scene.grasping(obj)

    if scene.is_region(target):
        goal = lambda: scene.site_pos(target)  # noqa: E731
        surface = lambda: float(scene.site_pos(target)[2])  # noqa: E731
    else:
        goal = lambda: scene.pos(target)  # noqa: E731
        surface = lambda: scene.top_z(target) if relation == "in" else scene.pos(target)[2] + 0.01  # noqa: E731

    if relation == "in":
        # Into a container: drop from above its rim.
        def release_z() -> float:
            return surface() + grasp_height + 0.08
    else:

        def release_z() -> float:
            return surface() + grasp_height + 0.02

    gplan = draw_grasp_plan(rng)
    gplan.lift_height = float(rng.uniform(0.2, 0.26))
    # Come down to the object from above its tall neighbours (fingers hang below the grip).
    near = height_over_path(obj_pos()[:2], obj_pos()[:2], others)
    gplan.approach_height = max(gplan.approach_height, near + CLEAR_ABOVE - grip_z)
    pplan = draw_place_plan(rng, max_offset=0.008)
    carry_z = max(surface() + grasp_height + 0.15, rest_z + gplan.lift_height)

    drop_xy = None
    if relation == "in" and scene.is_region(target) and fellow_objects > 1:
        # Two objects dropped on one spot: the second lands on the first and bounces out, or
        # rests on it without touching the container (LIBERO's In needs the contact).
        half = scene.region_half_xy(target)
        # A square region: line the objects up across their long sides (boxes lie along x
        # here); round ones (no long side) along y too, so both picks agree on the axis.
        hx, hy = scene.box(obj).half
        axis = (0 if hx < hy - 0.005 else 1) if abs(half[0] - half[1]) < 0.01 else None
        slots = container_slots(goal()[:2], half, fellow_objects, SLOT_MARGIN, axis=axis)
        inside = [
            scene.pos(o)[:2]
            for o in scene.inner.objects_dict
            if o != obj and scene.contains(target, o)
        ]
        drop_xy = pick_slot(slots, inside, scene.pos(obj)[:2]) - goal()[:2]

    def goal_xy() -> np.ndarray:
        g = goal()
        if drop_xy is not None:
            return g[:2] + drop_xy + offset
        return g[:2] + offset  # the grasp point is offset from the object centre

    phases = pick_phases(obj_pos, grasp_z, yaw, gplan, rest_z, lifted)
    pick_yaw = phases[1].yaw  # the live yaw, frozen once the fingers close
    phases += place_phases(goal_xy, release_z, carry_z, lambda: pick_yaw(), pplan, holding)
    # Leaving the last container (or starting) low, the straight path to the next object can
    # sweep the open fingers through a basket's rim or a carton: go over them first.
    eef = scene.eef_pos()
    above_z = grip_z + gplan.approach_height
    in_way = height_over_path(eef[:2], obj_pos()[:2], others)
    if in_way + CLEAR_ABOVE > min(eef[2], above_z):
        z_transit = in_way + CLEAR_ABOVE + 0.02

        def over_obstacles() -> np.ndarray:
            return np.array([*obj_pos()[:2], max(z_transit, grasp_z() + gplan.approach_height)])

        # Index 0: the pick's and place's retries (retry_to=0) also start with it.
        phases.insert(0, Phase("transit", over_obstacles, OPEN, pick_yaw, tol=0.03, max_steps=60))
    return WaypointExpert(phases, rng)


def _pinch_yaw(direction_xy: np.ndarray) -> float:
    """Hand yaw whose fingers close along `direction_xy` (at yaw 0 they close along world y)."""
    yaw = float(np.arctan2(direction_xy[1], direction_xy[0]) - np.pi / 2)
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def articulate_slide(
    scene: LiberoScene, region: str, want_open: bool, rng: np.random.Generator
) -> WaypointExpert:
    """Open / close a drawer: grasp its handle (the drawer's collision geom that sticks out
    farthest along the opening direction), pull or push it along the slide joint, let go."""
    sim, inner = scene.sim, scene.inner
    joint = inner.object_sites_dict[region].joints[0]
    jid = sim.model.joint_name2id(joint)
    body = int(sim.model.jnt_bodyid[jid])
    axis = np.array(sim.data.xmat[body]).reshape(3, 3) @ np.array(sim.model.jnt_axis[jid])
    parent = inner.get_object(inner.object_sites_dict[region].parent_name)
    ranges = parent.object_properties["articulation"]
    q_goal = float(np.mean(ranges["default_open_ranges" if want_open else "default_close_ranges"]))
    q_now = float(sim.data.qpos[sim.model.jnt_qposadr[jid]])
    out = axis * np.sign(
        np.mean(ranges["default_open_ranges"]) - np.mean(ranges["default_close_ranges"])
    )
    geoms = [g for g in range(sim.model.ngeom) if sim.model.geom_bodyid[g] == body]
    geoms = [g for g in geoms if sim.model.geom_contype[g] or sim.model.geom_conaffinity[g]]
    handle = max(geoms, key=lambda g: float(np.array(sim.data.geom_xpos[g]) @ out))
    grip = np.array(sim.data.geom_xpos[handle]) + np.array(
        [0.0, 0.0, float(rng.uniform(0.0, 0.006))]
    )
    yaw = _pinch_yaw(out[:2])
    travel = axis * (q_goal - q_now)
    travel = travel + np.sign(q_goal - q_now) * axis * 0.02  # overshoot into the range
    # The open fingers span ~8 cm along the pull direction: centre them 3.5 cm outside the
    # handle bar so the inner finger comes down in the gap between bar and drawer front.
    pre = grip + out * float(rng.uniform(0.032, 0.038))
    high = pre + np.array([0.0, 0.0, 0.08])
    end = grip + travel
    return WaypointExpert(
        [
            Phase("open", lambda: high, OPEN, yaw, tol=0.03, min_steps=4, max_steps=60),
            Phase("above", lambda: high, OPEN, yaw, tol=0.008, rot_tol=0.06, max_steps=80),
            Phase("descend", lambda: pre, OPEN, yaw, tol=0.006, max_steps=60, speed=0.6),
            Phase("close", lambda: pre, CLOSE, yaw, tol=1.0, min_steps=12, max_steps=12),
            Phase("pull", lambda: end, CLOSE, yaw, tol=0.01, max_steps=120, speed=0.8),
            # Opening fingers spread back toward the drawer front: move out as they open, so
            # the inner finger does not push the drawer closed again.
            Phase(
                "release", lambda: end + out * 0.045, OPEN, yaw, tol=1.0, min_steps=10, max_steps=10
            ),
            Phase(
                "retreat",
                lambda: end + out * 0.08 + np.array([0, 0, 0.08]),
                OPEN,
                yaw,
                tol=0.02,
                max_steps=50,
            ),
        ],
        rng,
    )


def turn_knob(scene: LiberoScene, name: str, rng: np.random.Generator) -> WaypointExpert:
    """Turn a stove knob on: pinch its bar from above and rotate the hand about the knob's
    hinge (positive angle) past LIBERO's turn-on threshold."""
    sim, inner = scene.sim, scene.inner
    obj = inner.get_object(name)
    jid = sim.model.joint_name2id(obj.joints[0])
    body = int(sim.model.jnt_bodyid[jid])
    target_q = float(np.mean(obj.object_properties["articulation"]["default_turnon_ranges"]))
    geoms = [
        g
        for g in range(sim.model.ngeom)
        if sim.model.geom_bodyid[g] == body and sim.model.geom_contype[g]
    ]
    bar = max(geoms, key=lambda g: float(np.prod(sim.model.geom_size[g])))  # the grip bar
    mat = np.array(sim.data.geom_xmat[bar]).reshape(3, 3)
    size = np.array(sim.model.geom_size[bar])
    thin = mat[:, int(np.argmin(np.where(np.abs(mat[2]) > 0.9, np.inf, size)))]
    yaw0 = _pinch_yaw(thin[:2])
    top = np.array(sim.data.geom_xpos[bar]) + np.array([0.0, 0.0, float(rng.uniform(0.0, 0.006))])
    high = top + np.array([0.0, 0.0, 0.1])
    turned = yaw0 + (target_q - float(sim.data.qpos[sim.model.jnt_qposadr[jid]])) + 0.3
    return WaypointExpert(
        [
            Phase("open", lambda: high, OPEN, yaw0, tol=0.03, min_steps=4, max_steps=60),
            Phase("above", lambda: high, OPEN, yaw0, tol=0.008, rot_tol=0.06, max_steps=80),
            Phase("descend", lambda: top, OPEN, yaw0, tol=0.006, max_steps=60, speed=0.6),
            Phase("close", lambda: top, CLOSE, yaw0, tol=1.0, min_steps=10, max_steps=10),
            Phase("turn", lambda: top, CLOSE, turned, tol=0.02, rot_tol=0.05, max_steps=80),
            Phase("release", lambda: top, OPEN, turned, tol=1.0, min_steps=8, max_steps=8),
            Phase("retreat", lambda: high, OPEN, turned, tol=0.02, max_steps=50),
        ],
        rng,
    )


class WaitForRest:
    """Holds still (gripper open) until no object moves faster than `still` m/s, at most
    `max_steps`. Some LIBERO init states put objects into the table (LIVING_ROOM_SCENE2's milk,
    orange juice and ketchup sit 2.7 cm too low): they are thrown up ~0.5 m at the first steps
    and land during the next ~15, so a plan made at step 0 sees a milk carton in mid-air.
    A scene at rest costs no step; once something moved, it must be still for `calm` steps
    (a bouncing carton is slow for an instant at the top of each bounce)."""

    def __init__(
        self, scene: LiberoScene, *, still: float = 0.02, calm: int = 3, max_steps: int = 40
    ) -> None:
        self.scene = scene
        self.still = still
        self.calm = calm
        self.max_steps = max_steps
        self._steps = 0
        self._still_for = 0
        self._moved = False
        self._done = False
        self.phase_name = "settle"

    def _fastest(self) -> float:
        data, inner = self.scene.sim.data, self.scene.inner
        speeds = [
            np.linalg.norm(data.get_body_xvelp(o.root_body)) for o in inner.objects_dict.values()
        ]
        return float(max(speeds, default=0.0))

    @property
    def done(self) -> bool:
        if not self._done:
            if self._fastest() > self.still:
                self._moved, self._still_for = True, 0
            else:
                self._still_for += 1
            needed = self.calm if self._moved else 1
            self._done = self._still_for >= needed or self._steps >= self.max_steps
        return self._done

    def act(self, view: RobotView) -> np.ndarray:
        self._steps += 1
        return hold_action(OPEN)


class SequenceExpert:
    """Runs sub-experts one after another (one per goal predicate)."""

    def __init__(self, parts: list[Callable[[], Any]]) -> None:
        self._make = parts
        self._current: Any = None
        self._index = 0

    @property
    def done(self) -> bool:
        return self._index >= len(self._make)

    def act(self, view: RobotView) -> np.ndarray:
        while not self.done:
            if self._current is None:
                self._current = self._make[self._index]()  # planned from the scene as it is now
            if not self._current.done:
                return self._current.act(view)
            self._current = None
            self._index += 1
        return hold_action(-1.0)


def _primitive(
    scene: LiberoScene, goal: list[str], rng: np.random.Generator, fellows: int = 1
) -> Callable[[], Any]:
    pred = goal[0].lower()
    if pred in ("in", "on") and len(goal) == 3 and not scene.is_region(goal[1]):
        obj, target = goal[1], goal[2]
        return lambda: pick_and_place(scene, obj, target, pred, rng, fellow_objects=fellows)
    if pred in ("open", "close") and len(goal) == 2 and _slides(scene, goal[1]):
        region = goal[1]
        return lambda: articulate_slide(scene, region, pred == "open", rng)
    if pred == "turnon" and len(goal) == 2 and _has_knob(scene, goal[1]):
        name = goal[1]
        return lambda: turn_knob(scene, name, rng)
    raise NoLiberoExpert(
        f"{scene.env.task.task_id}: no scripted expert for goal {tuple(goal)} (primitives: "
        "pick-and-place for In/On, drawers for Open/Close, stove knobs for Turnon); fix: use "
        "a task the expert table in docs/experts.md lists"
    )


def _slides(scene: LiberoScene, region: str) -> bool:
    """A drawer region: one slide joint (doors are hinges: no primitive yet)."""
    site = scene.inner.object_sites_dict.get(region) if scene.inner is not None else None
    joints = list(getattr(site, "joints", []) or [])
    if len(joints) != 1:
        return False
    jid = scene.sim.model.joint_name2id(joints[0])
    return int(scene.sim.model.jnt_type[jid]) == 2  # mjJNT_SLIDE


def _has_knob(scene: LiberoScene, name: str) -> bool:
    if scene.inner is None:
        return False
    obj = scene.inner.fixtures_dict.get(name)
    return obj is not None and "default_turnon_ranges" in obj.object_properties.get(
        "articulation", {}
    )


def _plan(scene: LiberoScene, goals: list[list[str]]) -> list[list[str]]:
    """Order the goal predicates into steps: open drawers first, then place objects (into a
    drawer region only once it is open: an `Open` step is added when it is closed), then turn
    knobs, then close drawers/doors last (a drawer is closed after something went in)."""
    rank = {"open": 0, "in": 1, "on": 1, "turnon": 2, "close": 3}
    steps: list[list[str]] = []
    for g in sorted(goals, key=lambda g: rank.get(g[0].lower(), 1)):
        pred = g[0].lower()
        if pred in ("in", "on") and len(g) == 3 and _slides(scene, g[2]):
            site = scene.inner.object_sites_dict[g[2]]
            parent = scene.inner.get_object(site.parent_name)
            jid = scene.sim.model.joint_name2id(site.joints[0])
            q = float(scene.sim.data.qpos[scene.sim.model.jnt_qposadr[jid]])
            if not parent.is_open(q) and ["open", g[2]] not in steps:
                steps.append(["open", g[2]])
        steps.append(list(g))
    return steps


def make_libero_expert(env: Any, rng: np.random.Generator) -> SequenceExpert:
    scene = LiberoScene(env)
    steps = _plan(scene, env.goal_state())
    parts = [_primitive(scene, g, rng, _fellows(steps, g)) for g in steps]
    return SequenceExpert([lambda: WaitForRest(scene), *parts])


def _fellows(steps: list[list[str]], goal: list[str]) -> int:
    """How many `In` steps put an object into the same region as `goal` (1 if not `In`)."""
    if goal[0].lower() != "in" or len(goal) != 3:
        return 1
    return sum(1 for g in steps if g[0].lower() == "in" and len(g) == 3 and g[2] == goal[2])


def has_libero_expert(env: Any) -> bool:
    try:
        make_libero_expert(env, np.random.default_rng(0))
    except NoLiberoExpert:
        return False
    return True
