"""Demonstrations as LeRobotDataset (v3, lerobot 0.6.1) episodes, appended crash-safely.

Layout (docs/architecture.md "Dataset layout"; the names are ``uqvla_client.dataset_keys``):
cameras "observation.images.<name>" (dtype "image", uint8 H x W x 3, no video),
"observation.state" float32 (8,), "observation.environment_state" float32 (F,) when recorded,
"action" float32 (7,), per-frame int64 (1,) "init_state_id" and "query_index", the language
instruction as the LeRobot ``task`` string, fps 20, ``robot_type`` "panda", and the state,
action and environment-state ``names``. Episode-level "demo_id", "query_id", "task_id" and
"success" are extra columns of the episodes metadata (meta/episodes/...) *and* per-frame
features "episode.<column>" (constant over the episode): LeRobot's delete/split tools rebuild
meta/episodes from their own columns, but keep every per-frame feature, so
:func:`episode_metadata` falls back to the frames.

The dataset root is a plain LeRobotDataset folder (``cp -r`` / ``tar`` copy it whole).
Why a staging copy: LeRobot's writer keeps parquet files open and rewrites info.json /
stats.json / tasks.parquet in place, so a process killed inside ``save_episode`` or before
``finalize`` leaves a folder that does not load. Here nothing touches the published dataset
while an episode is recorded (frames are buffered in memory by :class:`Demonstration`), and an
append runs in a private staging folder next to the root:

    <root>/                       the published dataset (what readers open)
    .<name>.staging-*/            the next version, being written (hidden sibling)
    .<name>.lock                  serialises writers (flock), across processes
    .<name>.publish.json          only while (or after a crash while) files are moved in

The staging folder starts as a clone of the root in which the immutable parquet shards
(data/ and meta/episodes/; LeRobot's resume always opens *new* shard files) are hard links and
the small files LeRobot rewrites are real copies. LeRobot's own ``resume`` / ``add_frame`` /
``save_episode`` / ``finalize`` append there. Publishing then renames the new files into the
root: first the new shards (new names), then tasks.parquet and stats.json, and meta/info.json
last. info.json is the commit point: LeRobot reads it first and serves its ``total_frames``
rows (the first ones, in shard order), and our readers keep episodes below its
``total_episodes``, so a reader sees the old or the new dataset, never a half-written one; a
crash mid-publish leaves the old one, and the next writer deletes the unpublished shards.

Datasets written before this layout (root = symlink into ``.<name>.versions/vNNNNNN``) still
load (readers follow the symlink) and are appended to in their own layout, feature names
included, so a run started by older code keeps one consistent dataset.

Appends are idempotent per ``demo_id``: a job retried after its worker died (having already
published) does not add a duplicate episode. Appending checks the dataset's features (and
that all episodes come from one suite unless ``allow_mixed_suites``); ``check_collect`` runs
the same check before anything is simulated.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import shutil
import uuid
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uqvla_client import dataset_keys as keys
from uqvla_client.atomic import atomic_write_text, fsync_dir, replace_file
from uqvla_client.types import Observation

log = logging.getLogger(__name__)

FPS = 20
DEFAULT_REPO_ID = "uqvla/demonstrations"
# Parquet shards LeRobot never reopens for writing on resume: safe to share by hard link.
_IMMUTABLE_DIRS = ("data", "meta/episodes")
_INFO = "meta/info.json"
# Demonstrations store images, never videos; naming pyav skips probing torchcodec, whose
# missing FFmpeg libraries otherwise log a page of tracebacks per dataset opened.
IMAGE_ONLY_BACKEND = "pyav"
_KEEP_VERSIONS = 2  # legacy layout only


class DatasetLayoutError(ValueError):
    """A demonstration does not match the dataset's features. ``field`` names the feature."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


class MixedSuitesError(DatasetLayoutError):
    """Episodes of several suites would share one dataset (``allow_mixed_suites`` not set)."""

    def __init__(self, root: Path, have: Iterable[str], new: Iterable[str]) -> None:
        have, new = sorted(set(have)), sorted(set(new))
        what = (
            f"dataset {root} holds suite(s) {have}; refusing to add {sorted(set(new) - set(have))}"
            if have
            else f"refusing to start dataset {root} with episodes of several suites {new}"
        )
        super().__init__(
            keys.TASK_ID,
            f"{what} (pass allow_mixed_suites / --allow-mixed-suites to mix suites)",
        )


@dataclass(frozen=True)
class Layout:
    """How a dataset names things: today's layout, or the one of an older dataset."""

    env_state_key: str = keys.ENV_STATE
    frame_episode_columns: bool = True  # the "episode.<column>" per-frame copies
    names: bool = True  # fill LeRobot ``names`` of state / action / environment state
    # Our columns in meta/episodes. Off where a LeRobot edit tool dropped them: every shard of
    # meta/episodes must keep one schema, or LeRobot cannot load them together.
    episode_columns: bool = True

    @classmethod
    def of(cls, root: Path, features: dict) -> Layout:
        """The layout of the existing dataset at ``root`` with these LeRobot features."""
        import pyarrow.parquet as pq

        shard = min((root / "meta" / "episodes").glob("*/*.parquet"), default=None)
        return cls(
            env_state_key=keys.env_state_key(features) or keys.ENV_STATE,
            frame_episode_columns=keys.FRAME_EPISODE_COLUMNS[keys.SUCCESS] in features,
            names=features.get(keys.STATE, {}).get("names") is not None,
            episode_columns=shard is not None
            and keys.DEMO_ID in pq.ParquetFile(shard).schema_arrow.names,
        )


def feature_spec(
    cameras: dict[str, tuple[int, ...]],
    state_dim: int,
    action_dim: int,
    env_state_dim: int | None,
    layout: Layout = Layout(),
) -> dict[str, dict]:
    """The LeRobot features of a demonstration (``cameras``: name -> (H, W, C))."""

    def vector(key: str, dim: int, names_key: str) -> dict:
        names = keys.names_for(names_key, dim) if layout.names else None
        return {"dtype": "float32", "shape": (dim,), "names": names}

    feats: dict[str, dict] = {}
    for name, shape in sorted(cameras.items()):
        feats[keys.image_key(name)] = {
            "dtype": "image",
            "shape": tuple(shape),
            "names": ["height", "width", "channels"],
        }
    feats[keys.STATE] = vector(keys.STATE, state_dim, keys.STATE)
    if env_state_dim is not None:
        feats[layout.env_state_key] = vector(layout.env_state_key, env_state_dim, keys.ENV_STATE)
    feats[keys.ACTION] = vector(keys.ACTION, action_dim, keys.ACTION)
    feats[keys.INIT_STATE_ID] = {"dtype": "int64", "shape": (1,), "names": None}
    feats[keys.QUERY_INDEX] = {"dtype": "int64", "shape": (1,), "names": None}
    if layout.frame_episode_columns:
        for column, key in keys.FRAME_EPISODE_COLUMNS.items():
            dtype = "bool" if column == keys.SUCCESS else "string"
            feats[key] = {"dtype": dtype, "shape": (1,), "names": None}
    return feats


@dataclass
class Demonstration:
    """One episode buffered in memory until it is complete (then written in one go)."""

    task: str  # the language instruction, stored as the LeRobot task string
    task_id: str
    init_state_id: int
    query_id: str = ""
    query_index: int = -1
    demo_id: str = ""  # idempotency key (e.g. the job id); generated when empty
    success: bool = True
    images: dict[str, list[np.ndarray]] = field(default_factory=dict)
    states: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    features: list[np.ndarray] | None = None  # the environment state (object poses)

    def add(self, obs: Observation, action: np.ndarray) -> None:
        """Record the observation a step was taken from and the action taken."""
        if not self.states:
            self.images = {name: [] for name in obs.images}
            self.features = [] if obs.features is not None else None
        if set(obs.images) != set(self.images):
            raise DatasetLayoutError(
                "observation.images", f"cameras {sorted(obs.images)} != {sorted(self.images)}"
            )
        for name, img in obs.images.items():
            self.images[name].append(np.asarray(img, dtype=np.uint8))
        self.states.append(np.asarray(obs.state, dtype=np.float32))
        self.actions.append(np.asarray(action, dtype=np.float32).reshape(-1))
        if self.features is not None:
            if obs.features is None:
                raise DatasetLayoutError(keys.ENV_STATE, "missing in a later frame")
            self.features.append(np.asarray(obs.features, dtype=np.float32))

    def __len__(self) -> int:
        return len(self.states)

    def lerobot_features(self, layout: Layout = Layout()) -> dict[str, dict]:
        """The LeRobot feature spec this demonstration needs (docs/architecture.md "Dataset layout")."""
        if not self.states:
            raise DatasetLayoutError("frames", "a demonstration needs at least one frame")
        return feature_spec(
            {name: frames[0].shape for name, frames in self.images.items()},
            self.states[0].shape[0],
            self.actions[0].shape[0],
            self.features[0].shape[0] if self.features is not None else None,
            layout,
        )

    def lerobot_frames(self, layout: Layout = Layout()) -> Iterator[dict]:
        episode = {
            keys.DEMO_ID: self.demo_id,
            keys.QUERY_ID: self.query_id,
            keys.TASK_ID: self.task_id,
            keys.SUCCESS: np.array([bool(self.success)]),
        }
        for t in range(len(self)):
            frame: dict = {keys.image_key(n): imgs[t] for n, imgs in self.images.items()}
            frame[keys.STATE] = self.states[t]
            if self.features is not None:
                frame[layout.env_state_key] = self.features[t]
            frame[keys.ACTION] = self.actions[t]
            frame[keys.INIT_STATE_ID] = np.array([self.init_state_id], dtype=np.int64)
            frame[keys.QUERY_INDEX] = np.array([self.query_index], dtype=np.int64)
            if layout.frame_episode_columns:
                for column, key in keys.FRAME_EPISODE_COLUMNS.items():
                    frame[key] = episode[column]
            frame["task"] = self.task
            yield frame


class DemonstrationWriter:
    """Appends :class:`Demonstration` episodes to the dataset at ``root`` (crash-safe, idempotent).

    ``root`` may be new, an empty folder, or an existing LeRobotDataset whose features match
    (made by this writer, by LeRobot's tools, or by an older uqvla). Safe to use from several
    processes at once (appends are serialised by a file lock).
    """

    def __init__(
        self,
        root: str | Path,
        *,
        repo_id: str = DEFAULT_REPO_ID,
        fps: int = FPS,
        robot_type: str = keys.ROBOT_TYPE,
        allow_mixed_suites: bool = False,
    ):
        self.root = Path(root).absolute()
        self.repo_id = repo_id
        self.fps = fps
        self.robot_type = robot_type
        self.allow_mixed_suites = allow_mixed_suites
        self._versions = self.root.parent / f".{self.root.name}.versions"  # legacy layout
        self._lock_path = self.root.parent / f".{self.root.name}.lock"
        self._journal = self.root.parent / f".{self.root.name}.publish.json"
        _check_root(self.root)

    def append(self, demo: Demonstration) -> int:
        """Publish one episode; returns its episode index (the existing one for a known demo_id)."""
        return self.append_many([demo])[0]

    def append_many(self, demos: Sequence[Demonstration]) -> list[int]:
        """Publish several episodes as one atomic version (all or none become visible)."""
        for demo in demos:
            if not demo.demo_id:
                demo.demo_id = uuid.uuid4().hex
        self.root.parent.mkdir(parents=True, exist_ok=True)
        # Imported before the lock: a worker's first append imports LeRobot, HF datasets and
        # torch (seconds of CPU), and under the lock every other writer of this dataset waited
        # for it (bench/study.py's D_pre: one worker idle ~3.5 s while the other imported).
        import lerobot.datasets.lerobot_dataset  # noqa: F401
        from lerobot.utils.utils import SuppressProgressBars  # datasets' "Map" bars per append

        with self._locked(), SuppressProgressBars():
            self._recover()
            exists = _is_dataset(self.root)
            rows = episode_metadata(self.root) if exists else []
            existing = {  # a dataset not made by us may have no demo ids
                row.get(keys.DEMO_ID): int(row[keys.EPISODE_INDEX]) for row in rows
            }
            existing.pop(None, None)
            todo = [d for d in demos if d.demo_id not in existing]
            if not todo:
                return [existing[d.demo_id] for d in demos]
            _check_suites(self.root, rows, [d.task_id for d in todo], self.allow_mixed_suites)
            legacy = self.root.is_symlink()
            if legacy:
                staging = self._versions / f"staging-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            else:
                staging = self._staging_dir()
            try:
                new_ids, linked = self._write_version(staging, exists, todo, len(rows))
                if legacy:
                    self._publish_version(staging)
                elif exists:
                    self._publish_files(staging, linked)
                else:
                    self._publish_new(staging)
            finally:
                shutil.rmtree(staging, ignore_errors=True)
            existing.update(new_ids)
            if legacy:
                self._collect_old_versions()
            return [existing[d.demo_id] for d in demos]

    def num_episodes(self) -> int:
        return len(episode_metadata(self.root)) if _is_dataset(self.root) else 0

    # ---- internals -------------------------------------------------------------------------

    def _write_version(
        self, staging: Path, exists: bool, demos: Sequence[Demonstration], first_index: int
    ) -> tuple[dict[str, int], dict[Path, tuple[int, int, int]]]:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        linked: dict[Path, tuple[int, int, int]] = {}
        if not exists:
            layout = Layout()
            dataset = LeRobotDataset.create(
                self.repo_id,
                self.fps,
                demos[0].lerobot_features(layout),
                root=staging,
                robot_type=self.robot_type,
                use_videos=False,
                video_backend=IMAGE_ONLY_BACKEND,
            )
        else:
            linked = _clone_version(self.root.resolve(), staging)
            dataset = LeRobotDataset.resume(
                self.repo_id, root=staging, video_backend=IMAGE_ONLY_BACKEND
            )
            layout = Layout.of(staging, dataset.meta.features)
        new_ids: dict[str, int] = {}
        for offset, demo in enumerate(demos):
            check_layout(dataset.meta.features, demo.lerobot_features(layout))
            if dataset.meta.fps != self.fps:
                raise DatasetLayoutError(
                    "fps", f"dataset has fps {dataset.meta.fps}, writer uses {self.fps}"
                )
            index = first_index + offset
            if layout.episode_columns:
                _attach_episode_columns(dataset, demo)
            for frame in demo.lerobot_frames(layout):
                dataset.add_frame(frame)
            dataset.save_episode()
            new_ids[demo.demo_id] = index
        dataset.finalize()
        # LeRobot stages PNGs under images/ and deletes them after embedding; drop the empty dirs.
        shutil.rmtree(staging / "images", ignore_errors=True)
        _check_links_untouched(linked)
        _fsync_tree(staging)
        return new_ids, linked

    def _publish_new(self, staging: Path) -> None:
        """A new dataset: one rename of the whole folder (an empty ``root`` is replaced)."""
        os.rename(staging, self.root)
        fsync_dir(self.root.parent)

    def _publish_files(self, staging: Path, linked: dict[Path, tuple[int, int, int]]) -> None:
        """Rename the staging version's new and changed files into the root, info.json last."""
        moved = [p for p in sorted(staging.rglob("*")) if p.is_file() and p not in linked]
        rel = {p: p.relative_to(staging).as_posix() for p in moved}
        shards = [p for p in moved if _is_shard(rel[p])]
        for p in shards:
            if (self.root / rel[p]).exists():  # LeRobot reused a shard name: never overwrite
                raise RuntimeError(f"{self.root / rel[p]}: a new shard would replace an old one")
        info = staging / _INFO
        rest = [p for p in moved if p not in shards and p != info]
        # The journal lets the next writer delete shards of a publish that did not commit.
        old_total = _total_episodes(self.root)
        atomic_write_text(
            self._journal,
            json.dumps({"total_episodes": old_total, "shards": [rel[p] for p in shards]}),
        )
        for p in [*shards, *rest, info]:
            target = self.root / rel[p]
            target.parent.mkdir(parents=True, exist_ok=True)
            replace_file(p, target)
        self._journal.unlink()

    def _publish_version(self, staging: Path) -> None:
        """Legacy layout: the new version folder becomes visible by swapping the root symlink."""
        version = self._versions / f"v{self._next_version_number():06d}"
        os.rename(staging, version)
        tmp_link = self.root.parent / f".{self.root.name}.link-{uuid.uuid4().hex[:8]}"
        os.symlink(os.path.relpath(version, self.root.parent), tmp_link)
        os.replace(tmp_link, self.root)  # atomic: readers see the old or the new version
        fsync_dir(self.root.parent)

    def _staging_dir(self) -> Path:
        return self.root.parent / f".{self.root.name}.staging-{os.getpid()}-{uuid.uuid4().hex[:8]}"

    def _recover(self) -> None:
        """Under the lock: undo what a crashed writer left (staging copies, uncommitted shards)."""
        for path in self.root.parent.glob(f".{self.root.name}.staging-*"):
            shutil.rmtree(path, ignore_errors=True)
        if self._versions.is_dir():
            for path in self._versions.iterdir():
                if path.name.startswith("staging-"):
                    shutil.rmtree(path, ignore_errors=True)
        for path in self.root.parent.glob(f".{self.root.name}.link-*"):
            path.unlink(missing_ok=True)
        if self._journal.exists():
            journal = json.loads(self._journal.read_text())
            if _total_episodes(self.root) == journal["total_episodes"]:  # did not commit
                for rel in journal["shards"]:
                    log.warning("%s: removing %s of a publish that did not finish", self.root, rel)
                    (self.root / rel).unlink(missing_ok=True)
            self._journal.unlink()

    def _next_version_number(self) -> int:
        numbers = [int(p.name[1:]) for p in self._version_dirs()]
        return max(numbers, default=0) + 1

    def _version_dirs(self) -> list[Path]:
        if not self._versions.is_dir():
            return []
        return sorted(
            p for p in self._versions.iterdir() if p.name.startswith("v") and p.name[1:].isdigit()
        )

    def _collect_old_versions(self) -> None:
        current = self.root.resolve()
        old = [p for p in self._version_dirs() if p != current]
        for path in old[: max(0, len(old) - (_KEEP_VERSIONS - 1))]:
            shutil.rmtree(path, ignore_errors=True)

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        with open(self._lock_path, "a+") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)


def check_collect(
    root: str | Path,
    task_ids: Iterable[str],
    *,
    camera_size: int,
    render: bool = True,
    allow_mixed_suites: bool = False,
    fps: int = FPS,
) -> None:
    """Before simulating: would demonstrations of ``task_ids`` fit the dataset at ``root``?

    Raises :class:`DatasetLayoutError` naming the first mismatched feature (or
    :class:`MixedSuitesError`); a new or empty ``root`` always fits.
    """
    root = Path(root).absolute()
    task_ids = sorted(set(task_ids))
    _check_root(root)
    if not task_ids:
        return
    exists = _is_dataset(root)
    _check_suites(root, episode_metadata(root) if exists else [], task_ids, allow_mixed_suites)
    if not exists:
        return
    # meta/info.json read as JSON, not with LeRobot's load_info: importing lerobot.datasets
    # costs 4-7 s of one core holding the GIL (it pulls in transformers), and the controller
    # calls this before every round's collection, with its embedded service in the same process.
    info = json.loads((root / _INFO).read_text())
    if info.get("fps") != fps:
        raise DatasetLayoutError(
            "fps", f"dataset {root} has fps {info.get('fps')}, collection uses {fps}"
        )
    features = info.get("features") or {}
    layout = Layout.of(root, features)
    for task_id in task_ids:
        wanted = expected_features(task_id, camera_size=camera_size, render=render, layout=layout)
        check_layout(features, wanted, where=f"dataset {root} ({task_id}): ")


def expected_features(
    task_id: str, *, camera_size: int, render: bool = True, layout: Layout = Layout()
) -> dict[str, dict]:
    """The features a demonstration of ``task_id`` will have, known without building the env."""
    from uqvla_sim.env_api import ACTION_DIM, FEATURE_DIM, STATE_DIM
    from uqvla_sim.envs import camera_names

    cams = camera_names(task_id) if render else ()
    return feature_spec(
        {c: (camera_size, camera_size, 3) for c in cams}, STATE_DIM, ACTION_DIM, FEATURE_DIM, layout
    )


def check_layout(existing: dict, wanted: dict, where: str = "") -> None:
    """Raise :class:`DatasetLayoutError` naming the first feature of ``wanted`` that differs."""
    for key, spec in wanted.items():
        if key not in existing:
            raise DatasetLayoutError(key, f"{where}not a feature of the existing dataset")
        have = existing[key]
        if have["dtype"] != spec["dtype"] or tuple(have["shape"]) != tuple(spec["shape"]):
            raise DatasetLayoutError(
                key,
                f"{where}dtype/shape {spec['dtype']} {tuple(spec['shape'])} != dataset's "
                f"{have['dtype']} {tuple(have['shape'])}",
            )
    user_keys = {k for k in existing if k == keys.ACTION or k.startswith("observation.")}
    user_keys |= {keys.INIT_STATE_ID, keys.QUERY_INDEX, *keys.FRAME_EPISODE_COLUMNS.values()}
    missing = sorted((user_keys & set(existing)) - set(wanted))
    if missing:
        raise DatasetLayoutError(missing[0], f"{where}missing from the demonstration")


def open_demonstrations(root: str | Path, repo_id: str = DEFAULT_REPO_ID):
    """Open a published demonstrations dataset read-only (a local folder, never the hub)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=Path(root), video_backend=IMAGE_ONLY_BACKEND)


def episode_metadata(root: str | Path) -> list[dict]:
    """Per-episode rows: episode_index, length, tasks, demo_id, query_id, task_id, success,
    init_state_id.

    The episode columns come from meta/episodes, or, where a LeRobot edit tool dropped them,
    from their per-frame copies. Only the episodes meta/info.json counts (the published ones).
    """
    import pyarrow.parquet as pq

    root = Path(root)
    total = _total_episodes(root)
    if not total:
        return []
    keep = [keys.EPISODE_INDEX, keys.LENGTH, "tasks", *keys.EPISODE_COLUMNS]
    rows = []
    # The shards read directly: LeRobot's load_episodes goes through datasets.from_parquet,
    # which rebuilds an Arrow cache: ~1.5 s per call measured on a 7-episode dataset (every
    # append and every training-table load calls this), against ~0.1 s for these reads.
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        shard = pq.ParquetFile(path)
        cols = [c for c in keep if c in shard.schema_arrow.names]
        rows.extend(shard.read(columns=cols).to_pylist())
    rows = sorted(
        (r for r in rows if int(r[keys.EPISODE_INDEX]) < total), key=lambda r: r[keys.EPISODE_INDEX]
    )
    features = json.loads((root / _INFO).read_text())["features"]
    from_frames = {keys.INIT_STATE_ID: keys.INIT_STATE_ID} if keys.INIT_STATE_ID in features else {}
    for column, key in keys.FRAME_EPISODE_COLUMNS.items():
        if key in features:
            from_frames[column] = key
    first: dict[int, dict] = {}
    for path in sorted((root / "data").glob("*/*.parquet")):
        # ParquetFile: pq.read_table(Path) takes ~1 s per file (measured), this ~10 ms.
        table = pq.ParquetFile(path).read(columns=[keys.EPISODE_INDEX, *from_frames.values()])
        index = table.column(keys.EPISODE_INDEX).to_pylist()
        values = {c: table.column(k).to_pylist() for c, k in from_frames.items()}
        for i, ep in enumerate(index):
            if ep not in first:
                first[ep] = {c: v[i] for c, v in values.items()}
    for row in rows:
        # meta/episodes wins; its value is absent after delete/split, None after merging such
        # a dataset with one that has it.
        for column, value in first.get(int(row[keys.EPISODE_INDEX]), {}).items():
            if row.get(column) is None:
                row[column] = value
    return rows


def _total_episodes(root: Path) -> int:
    path = root / _INFO
    return int(json.loads(path.read_text())["total_episodes"]) if path.is_file() else 0


def _is_dataset(root: Path) -> bool:
    return (root / _INFO).is_file()


def _check_root(root: Path) -> None:
    if root.is_symlink() or not root.exists():
        return
    if not root.is_dir():
        raise FileExistsError(f"root: {root} is a file, not a dataset folder")
    if not _is_dataset(root) and any(root.iterdir()):
        raise FileExistsError(
            f"root: {root} is a non-empty folder without meta/info.json, not a LeRobotDataset; "
            "choose a new or empty folder"
        )


def _check_suites(
    root: Path, rows: Sequence[dict], new_task_ids: Iterable[str], allow_mixed: bool
) -> None:
    from uqvla_sim.envs import suite_of

    have = {suite_of(str(r[keys.TASK_ID])) for r in rows if r.get(keys.TASK_ID)}
    new = {suite_of(t) for t in new_task_ids}
    if not allow_mixed and len(have | new) > 1:
        raise MixedSuitesError(root, have, new)


def _is_shard(rel: str) -> bool:
    return rel.endswith(".parquet") and any(rel.startswith(d + "/") for d in _IMMUTABLE_DIRS)


def _attach_episode_columns(dataset, demo: Demonstration) -> None:
    """Add our episode-level columns to LeRobot's per-episode metadata row.

    LeRobot's writer builds that row internally and hands it to ``meta.save_episode``; wrapping
    the bound method on this one (private, staging) instance adds the columns without forking
    the writer.
    """
    meta = dataset.meta
    original = type(meta).save_episode.__get__(meta)
    extra = {
        keys.DEMO_ID: demo.demo_id,
        keys.QUERY_ID: demo.query_id,
        keys.TASK_ID: demo.task_id,
        keys.SUCCESS: bool(demo.success),
    }

    def save_episode(episode_index, episode_length, episode_tasks, episode_stats, metadata):
        original(episode_index, episode_length, episode_tasks, episode_stats, {**metadata, **extra})

    meta.save_episode = save_episode


def _clone_version(src: Path, dst: Path) -> dict[Path, tuple[int, int, int]]:
    """Copy ``src`` to ``dst``: immutable parquet shards as hard links, everything else copied.

    Returns the linked files with (inode, size, mtime_ns), to verify afterwards that LeRobot
    did not write into a shared file (which would alter the published version).
    """
    linked: dict[Path, tuple[int, int, int]] = {}
    for path in src.rglob("*"):
        rel = path.relative_to(src)
        target = dst / rel
        if path.is_dir():
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        if _is_shard(rel.as_posix()):
            os.link(path, target)
            st = target.stat()
            linked[target] = (st.st_ino, st.st_size, st.st_mtime_ns)
        else:
            shutil.copy2(path, target)
    return linked


def _check_links_untouched(linked: dict[Path, tuple[int, int, int]]) -> None:
    for path, before in linked.items():
        st = path.stat()
        if (st.st_ino, st.st_size, st.st_mtime_ns) != before:
            raise RuntimeError(
                f"LeRobot modified a shared shard {path} in place; refusing to publish "
                "(the lerobot version may have changed its resume behaviour)"
            )


def _fsync_tree(root: Path) -> None:
    for path in root.rglob("*"):
        if path.is_file() and path.stat().st_nlink == 1:  # linked shards are already durable
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    fsync_dir(root)
