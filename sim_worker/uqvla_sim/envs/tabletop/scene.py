"""The tabletop scene: three wooden cubes, a soda can, an open bin, a plate and a yellow square.

Everything is made of robosuite 1.4 parts (BoxObject, CylinderObject, CanObject, a
CompositeObject bin, a visual geom on the table), so nothing has to be downloaded. All objects
have free joints, so one flattened mujoco state pins the whole layout (init-state pools).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from robosuite.environments.manipulation.single_arm_env import SingleArmEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import BoxObject, CanObject, CompositeObject, CylinderObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.mjcf_utils import CustomMaterial, array_to_string, new_geom

from uqvla_sim.envs.geometry import yaw_quat_wxyz

TABLE_FULL_SIZE = (0.8, 0.8, 0.05)
TABLE_OFFSET = np.array([0.0, 0.0, 0.8])
CUBE_HALF = 0.02
CAN_RADIUS = 0.033
CAN_BOTTOM = 0.06  # can body origin sits this far above its bottom
CAN_HEIGHT = 0.10
BIN_INNER_HALF = 0.07
BIN_WALL_HEIGHT = 0.05
BIN_FLOOR = 0.01  # floor thickness
PLATE_RADIUS = 0.065
PLATE_HALF_HEIGHT = 0.006
REGION_CENTER = np.array([0.13, 0.0])
REGION_HALF = 0.045

CUBES = ("red_cube", "green_cube", "blue_cube")
MOVABLE = (*CUBES, "can")
FIXTURES = ("bin", "plate")


def _wood(texture: str, name: str) -> CustomMaterial:
    return CustomMaterial(
        texture=texture,
        tex_name=name,
        mat_name=f"{name}_mat",
        tex_attrib={"type": "cube"},
        mat_attrib={"texrepeat": "1 1", "specular": "0.4", "shininess": "0.1"},
    )


class BinObject(CompositeObject):
    """An open square bin: a floor plus four low walls, heavy so the arm does not shove it."""

    def __init__(self, name: str) -> None:
        h, t, z = BIN_INNER_HALF + 0.008, 0.008, BIN_WALL_HEIGHT / 2
        sizes = [
            [h, h, BIN_FLOOR / 2],
            [t, h, z],
            [t, h, z],
            [h, t, z],
            [h, t, z],
        ]
        locs = [
            [0, 0, -z + BIN_FLOOR / 2],
            [h - t, 0, 0],
            [-(h - t), 0, 0],
            [0, h - t, 0],
            [0, -(h - t), 0],
        ]
        super().__init__(
            name=name,
            total_size=[h, h, z],
            geom_types=["box"] * 5,
            geom_sizes=sizes,
            geom_locations=locs,
            geom_names=["floor", "wall_px", "wall_nx", "wall_py", "wall_ny"],
            geom_rgbas=[[0.45, 0.3, 0.18, 1.0]] * 5,
            geom_frictions=[[1.0, 0.005, 0.0001]] * 5,
            density=4000.0,
            locations_relative_to_center=True,
        )


def make_objects() -> dict:
    return {
        "red_cube": BoxObject(
            "red_cube",
            size=[CUBE_HALF] * 3,
            rgba=[1, 0, 0, 1],
            material=_wood("WoodRed", "redwood"),
        ),
        "green_cube": BoxObject(
            "green_cube",
            size=[CUBE_HALF] * 3,
            rgba=[0, 1, 0, 1],
            material=_wood("WoodGreen", "greenwood"),
        ),
        "blue_cube": BoxObject(
            "blue_cube",
            size=[CUBE_HALF] * 3,
            rgba=[0, 0, 1, 1],
            material=_wood("WoodBlue", "bluewood"),
        ),
        "can": CanObject("can"),
        "bin": BinObject("bin"),
        "plate": CylinderObject(
            "plate",
            size=[PLATE_RADIUS, PLATE_HALF_HEIGHT],
            rgba=[0.92, 0.92, 0.9, 1],
            density=3000.0,
            friction=[1.0, 0.005, 0.0001],
            material=_wood("PlasterWhite", "plate_ceramic"),
        ),
    }


@dataclass(frozen=True)
class Placement:
    pos: np.ndarray  # xy on the table (world)
    yaw: float


class TabletopScene(SingleArmEnv):
    """A robosuite manipulation env holding the whole scene; tasks only read its state."""

    def __init__(self, **kwargs) -> None:
        self.table_full_size = TABLE_FULL_SIZE
        self.table_offset = TABLE_OFFSET
        self.scene_objects = make_objects()
        super().__init__(**kwargs)

    def reward(self, action=None) -> float:
        return 0.0  # tasks define success; robosuite's reward is unused

    def _load_model(self) -> None:
        super()._load_model()
        xpos = self.robots[0].robot_model.base_xpos_offset["table"](self.table_full_size[0])
        self.robots[0].robot_model.set_base_xpos(xpos)
        arena = TableArena(
            table_full_size=self.table_full_size,
            table_friction=(1.0, 0.005, 0.0001),
            table_offset=self.table_offset,
        )
        arena.set_origin([0, 0, 0])
        # The push target: a flat yellow square painted on the table (visual only).
        arena.table_body.append(
            new_geom(
                name="target_region",
                type="box",
                size=array_to_string([REGION_HALF, REGION_HALF, 0.0005]),
                pos=array_to_string([REGION_CENTER[0], REGION_CENTER[1], TABLE_FULL_SIZE[2] / 2]),
                group=1,
                contype="0",
                conaffinity="0",
                rgba="0.95 0.85 0.1 1",
            )
        )
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[r.robot_model for r in self.robots],
            mujoco_objects=list(self.scene_objects.values()),
        )

    def _setup_references(self) -> None:
        super()._setup_references()
        self.body_ids = {
            name: self.sim.model.body_name2id(obj.root_body)
            for name, obj in self.scene_objects.items()
        }

    def _reset_internal(self) -> None:
        super()._reset_internal()
        # A fixed, valid layout; the init-state pools overwrite it with sampled placements.
        default = {
            "red_cube": Placement(np.array([-0.1, -0.08]), 0.0),
            "green_cube": Placement(np.array([-0.1, 0.0]), 0.0),
            "blue_cube": Placement(np.array([-0.1, 0.08]), 0.0),
            "can": Placement(np.array([0.0, 0.0]), 0.0),
            "bin": Placement(np.array([0.0, 0.22]), 0.0),
            "plate": Placement(np.array([0.0, -0.22]), 0.0),
        }
        self.place_all(default)

    @property
    def table_z(self) -> float:
        return float(self.table_offset[2])

    def place_all(self, placements: dict[str, Placement]) -> None:
        for name, pl in placements.items():
            obj = self.scene_objects[name]
            z = self.table_z - obj.bottom_offset[2] + 0.002
            qpos = np.concatenate([[pl.pos[0], pl.pos[1], z], yaw_quat_wxyz(pl.yaw)])
            self.sim.data.set_joint_qpos(obj.joints[0], qpos)
            self.sim.data.set_joint_qvel(obj.joints[0], np.zeros(6))


# Bump when sample_layout or the scene changes: stored init-state pools are then regenerated.
LAYOUT_VERSION = "2"

# Sampling regions of the layout (world xy, metres), kept inside the Panda's comfortable reach.
MOVABLE_X = (-0.15, 0.03)
MOVABLE_Y = (-0.11, 0.11)
# Fixtures sit clear of the movable band, so fingers reaching around an object miss them.
BIN_X, BIN_Y = (-0.05, 0.03), (0.25, 0.27)
PLATE_X, PLATE_Y = (-0.06, 0.04), (-0.26, -0.23)


def footprint(name: str) -> float:
    return CAN_RADIUS if name == "can" else CUBE_HALF * np.sqrt(2.0)


def sample_layout(rng: np.random.Generator) -> dict[str, Placement]:
    """Random non-overlapping placements (rejection sampling with a safety gap)."""
    out = {
        "bin": Placement(
            np.array([rng.uniform(*BIN_X), rng.uniform(*BIN_Y)]), float(rng.uniform(-0.2, 0.2))
        ),
        "plate": Placement(np.array([rng.uniform(*PLATE_X), rng.uniform(*PLATE_Y)]), 0.0),
    }
    for _ in range(1000):
        trial: dict[str, Placement] = {}
        for name in MOVABLE:
            trial[name] = Placement(
                np.array([rng.uniform(*MOVABLE_X), rng.uniform(*MOVABLE_Y)]),
                float(rng.uniform(-np.pi, np.pi)),
            )
        names = list(trial)
        ok = all(
            np.linalg.norm(trial[a].pos - trial[b].pos) > footprint(a) + footprint(b) + 0.035
            for i, a in enumerate(names)
            for b in names[i + 1 :]
        )
        if ok:
            out.update(trial)
            return out
    raise RuntimeError("could not sample a collision-free tabletop layout")
