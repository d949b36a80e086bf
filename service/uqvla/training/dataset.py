"""Load LeRobotDataset v3 folders into in-memory frame tables.

The feature names are ``uqvla_client.dataset_keys`` (docs/architecture.md "Dataset layout").

Training reads whole columns once instead of calling ``__getitem__`` per frame: numeric
columns come straight out of the Arrow table, and camera images (stored as PNG by the
"image" dtype) are decoded once, resized to the policy's input size and cached as uint8, so
small image datasets train at the speed of the model and a low-dim dataset never touches
an image. Action chunks are built on the fly from the per-frame actions (see ``chunks``).
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch
from PIL import Image
from tqdm.auto import tqdm

from uqvla.policies.default.encoders import resize_uint8
from uqvla_client import dataset_keys
from uqvla_client.dataset_keys import ACTION as ACTION_KEY
from uqvla_client.dataset_keys import IMAGE_PREFIX
from uqvla_client.dataset_keys import STATE as STATE_KEY

# Decoded images are cached in RAM; refuse (with the fix in the message) beyond this.
MAX_IMAGE_CACHE_BYTES = 8 * 2**30


@dataclass
class FrameTable:
    """All frames of one dataset folder, in file order (episodes are contiguous)."""

    root: str
    state: np.ndarray  # (F, S) float32
    features: np.ndarray  # (F, Fd) float32, Fd = 0 when the dataset has none
    actions: np.ndarray  # (F, D) float32
    episode_end: np.ndarray  # (F,) int64: exclusive end row of each frame's episode
    task_index: np.ndarray  # (F,) int64 into ``tasks``
    tasks: list[str]
    images: dict[str, np.ndarray] = field(default_factory=dict)  # cam -> (F, H, W, 3) uint8

    def __len__(self) -> int:
        return self.state.shape[0]

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.images)


def _column(table: pa.Table, key: str, root: str | Path) -> np.ndarray:
    if key not in table.column_names:
        raise ValueError(f"dataset {root}: missing feature {key!r} (has {table.column_names})")
    col = table.column(key).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        values = col.flatten().to_numpy(zero_copy_only=False)
        return values.reshape(len(col), -1).astype(np.float32)
    return col.to_numpy(zero_copy_only=False)


def _decode_images(
    table: pa.Table, key: str, size: tuple[int, int], root: str | Path, progress: bool
) -> np.ndarray:
    cells = table.column(key).to_pylist()  # [{"bytes": b"...png", "path": ...}, ...]
    out = np.empty((len(cells), *size, 3), np.uint8)
    for i, cell in enumerate(tqdm(cells, desc=f"decode {key}", disable=not progress, leave=False)):
        if cell.get("bytes"):
            img = Image.open(io.BytesIO(cell["bytes"]))
        else:
            img = Image.open(Path(root) / cell["path"])
        arr = torch.from_numpy(np.array(img.convert("RGB")))[None]
        out[i] = resize_uint8(arr, size)[0].numpy()
    return out


def _data_table(root: Path) -> pa.Table:
    """Every frame row of the folder's data shards, shard after shard in sorted path order."""
    import pyarrow.parquet as pq

    shards = sorted((root / "data").glob("*/*.parquet"))
    if not shards:
        raise FileNotFoundError(f"{root}: no data shards under data/*/*.parquet")
    # ParquetFile.read: pq.read_table(path) goes through pyarrow.dataset discovery (slower).
    tables = [pq.ParquetFile(path).read() for path in shards]
    return pa.concat_tables(tables, promote_options="default")


def _task_names(root: Path) -> list[str]:
    """meta/tasks.parquet (a DataFrame indexed by task text) as a list indexed by task_index."""
    import pyarrow.parquet as pq

    path = root / "meta" / "tasks.parquet"
    if not path.is_file():
        return []
    frame = pq.ParquetFile(path).read().to_pandas()  # restores the task-text index
    tasks = [""] * (int(frame[dataset_keys.TASK_INDEX].max()) + 1 if len(frame) else 0)
    for name, idx in zip(frame.index, frame[dataset_keys.TASK_INDEX], strict=True):
        tasks[int(idx)] = str(name)
    return tasks


def load_frames(
    root: str | Path,
    *,
    cameras: Sequence[str] = (),
    image_size: tuple[int, int] = (128, 128),
    use_features: bool = True,
    progress: bool = True,
) -> FrameTable:
    """Read a LeRobotDataset v3 folder (local ``root`` only, never the hub).

    The data shards are read with pyarrow, in LeRobot's order (sorted shard paths): opening
    the folder as a ``LeRobotDataset`` goes through ``datasets.from_parquet``, which first
    builds an Arrow cache of every shard: 7.4 s for D_pre of the main job (3,222 frames) in a
    fresh process against 0.6 s here, and each training process paid it.
    """
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise FileNotFoundError(f"{root} is not a LeRobotDataset folder (no meta/info.json)")
    total_episodes = int(json.loads(info_path.read_text())["total_episodes"])
    table = _data_table(root)
    episode = _column(table, dataset_keys.EPISODE_INDEX, root).astype(np.int64)
    published = episode < total_episodes  # shards of an unfinished append: not yet
    if not published.all():
        table, episode = table.filter(pa.array(published)), episode[published]
    if len(episode) and np.any(np.diff(episode) < 0):
        order = np.argsort(episode, kind="stable")  # keep each episode's rows contiguous
        table = table.take(pa.array(order))
        episode = episode[order]
    # Episode boundaries: the row where each episode's run of rows ends.
    change = np.flatnonzero(np.diff(episode)) + 1
    ends = np.append(change, len(episode))
    starts = np.insert(change, 0, 0)
    episode_end = np.repeat(ends, ends - starts).astype(np.int64)
    env_key = dataset_keys.env_state_key(table.column_names) if use_features else None
    cache_bytes = len(episode) * image_size[0] * image_size[1] * 3 * len(cameras)
    if cache_bytes > MAX_IMAGE_CACHE_BYTES:
        raise ValueError(
            f"dataset {root}: caching {len(cameras)} camera(s) x {len(episode)} frames at "
            f"{image_size} needs {cache_bytes / 2**30:.1f} GiB; use a smaller image_size or fewer cameras"
        )
    images = {
        cam: _decode_images(table, IMAGE_PREFIX + cam, image_size, root, progress)
        if IMAGE_PREFIX + cam in table.column_names
        else None
        for cam in cameras
    }
    missing = [cam for cam, v in images.items() if v is None]
    if missing:
        raise ValueError(
            f"dataset {root}: missing camera feature(s) {[IMAGE_PREFIX + c for c in missing]}"
        )
    tasks = _task_names(root)
    n = len(episode)
    return FrameTable(
        root=str(root),
        state=_column(table, STATE_KEY, root),
        features=_column(table, env_key, root) if env_key else np.zeros((n, 0), np.float32),
        actions=_column(table, ACTION_KEY, root),
        episode_end=episode_end,
        task_index=_column(table, dataset_keys.TASK_INDEX, root).astype(np.int64),
        tasks=tasks,
        images=images,  # type: ignore[arg-type]
    )


def chunks(table: FrameTable, rows: np.ndarray, chunk_len: int) -> tuple[np.ndarray, np.ndarray]:
    """Action chunks starting at ``rows``: (B, H, D) actions and (B, H) bool "is real" mask.

    Past the episode end the last action is repeated and masked out of the loss (LeRobot's
    ``action_is_pad`` convention).
    """
    idx = rows[:, None] + np.arange(chunk_len)[None, :]
    end = table.episode_end[rows][:, None]
    valid = idx < end
    idx = np.minimum(idx, end - 1)
    return table.actions[idx], valid


def concat_tables(tables: Sequence[FrameTable]) -> FrameTable | None:
    """One table over several folders (e.g. all of D_new^(<=r)); None for an empty list.

    Rows keep their episodes contiguous; task indices are re-mapped onto one task list.
    """
    if not tables:
        return None
    if len(tables) == 1:
        return tables[0]
    cams = tables[0].cameras
    for t in tables[1:]:
        if t.cameras != cams or t.state.shape[1] != tables[0].state.shape[1]:
            raise ValueError(f"dataset {t.root}: cameras/state differ from {tables[0].root}")
        if (
            t.features.shape[1] != tables[0].features.shape[1]
            or t.actions.shape[1] != tables[0].actions.shape[1]
        ):
            raise ValueError(f"dataset {t.root}: feature/action dims differ from {tables[0].root}")
    tasks: list[str] = []
    task_index, ends, offset = [], [], 0
    for t in tables:
        remap = np.array([_intern(tasks, name) for name in t.tasks] or [0], np.int64)
        task_index.append(remap[t.task_index])
        ends.append(t.episode_end + offset)
        offset += len(t)
    return FrameTable(
        root=";".join(t.root for t in tables),
        state=np.concatenate([t.state for t in tables]),
        features=np.concatenate([t.features for t in tables]),
        actions=np.concatenate([t.actions for t in tables]),
        episode_end=np.concatenate(ends),
        task_index=np.concatenate(task_index),
        tasks=tasks,
        images={c: np.concatenate([t.images[c] for t in tables]) for c in cams},
    )


def _intern(names: list[str], name: str) -> int:
    if name not in names:
        names.append(name)
    return names.index(name)
