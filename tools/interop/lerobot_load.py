"""Load a vpa LeRobot export with the real lerobot and write what it sees to an .npz.

    HF_HUB_OFFLINE=1 .venv-lerobot/bin/python tools/interop/lerobot_load.py EXPORT OUT.npz
    HF_HUB_OFFLINE=1 .venv-lerobot/bin/python tools/interop/lerobot_load.py EXPORT OUT.npz \
        --to-video VIDEO_DIR      # also lerobot's image-to-video conversion of the export

Runs in the interop environment of ``make interop-lerobot`` (lerobot 0.6.1, Python 3.12), not
in vpa's: it imports lerobot, datasets and torch only. It reads every frame through
``LeRobotDataset(repo_id, root=EXPORT)`` (images as float CHW in [0, 1], turned back into
uint8 HWC), the data parquet through plain ``datasets.load_dataset`` (which must decode the
images: the features are embedded in the parquet), every frame again through
``StreamingLeRobotDataset`` (which reads the same embedded features), and the stats lerobot
loaded (quantiles included); the test compares all of it with the episodes.
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np


def to_uint8(chw: object) -> np.ndarray:
    """float (C, H, W) in [0, 1] → uint8 (H, W, C), as lerobot scaled it from uint8."""
    x = np.asarray(chw, dtype=np.float64)
    return np.rint(x * 255.0).astype(np.uint8).transpose(1, 2, 0)


def to_video(root: Path, dest: Path) -> dict[str, np.ndarray]:
    """Convert the export with lerobot's own image-to-video tool into ``dest``, then read the
    video dataset back with lerobot: its frames by camera, episode and frame index."""
    from lerobot.datasets.dataset_tools import convert_image_to_video_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    video = convert_image_to_video_dataset(LeRobotDataset("vpa/export", root=root),
                                           output_dir=dest, repo_id="vpa/export_video",
                                           num_workers=1)
    video = LeRobotDataset("vpa/export_video", root=dest)
    out: dict[str, list[np.ndarray]] = {f"video/{k}": [] for k in video.meta.video_keys}
    out["video/episode_index"], out["video/frame_index"] = [], []
    for i in range(len(video)):
        item = video[i]
        for k in video.meta.video_keys:
            out[f"video/{k}"].append(to_uint8(item[k]))
        out["video/episode_index"].append(np.asarray(int(item["episode_index"])))
        out["video/frame_index"].append(np.asarray(int(item["frame_index"])))
    return {k: np.stack(v) for k, v in out.items()}


def main() -> int:
    root, out = Path(sys.argv[1]), Path(sys.argv[2])
    video_dir = Path(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[3] == "--to-video" else None
    # by name: the repository has a datasets/ folder that a static checker would take for it
    datasets = importlib.import_module("datasets")
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.streaming_dataset import StreamingLeRobotDataset


    ds = LeRobotDataset("vpa/export", root=root)
    cam = ds.meta.camera_keys
    frames: dict[str, list[np.ndarray]] = {k: [] for k in cam}
    actions, ep_index, frame_index = [], [], []
    for i in range(len(ds)):
        item = ds[i]
        for k in cam:
            frames[k].append(to_uint8(item[k]))
        actions.append(np.asarray(item["action"], dtype=np.float32))
        ep_index.append(int(item["episode_index"]))
        frame_index.append(int(item["frame_index"]))

    plain = datasets.load_dataset("parquet", data_files=sorted(
        str(p) for p in (root / "data").glob("*/*.parquet")), split="train")
    first = plain[0][cam[0]]

    stream = StreamingLeRobotDataset("vpa/export", root=root, shuffle=False)
    streamed: dict[int, np.ndarray] = {}
    for item in stream:
        streamed[int(item["index"])] = to_uint8(item[cam[0]])
    stats = {k: sorted(v) for k, v in ds.meta.stats.items()}

    arrays = {f"frames/{k}": np.stack(v) for k, v in frames.items()}
    arrays["streamed"] = np.stack([streamed[i] for i in sorted(streamed)])
    arrays.update(actions=np.stack(actions), episode_index=np.array(ep_index),
                  frame_index=np.array(frame_index))
    if video_dir is not None:
        arrays.update(to_video(root, video_dir))
    arrays["report"] = np.array(json.dumps({
        "lerobot": lerobot.__version__, "datasets": datasets.__version__,
        "num_frames": ds.num_frames, "num_episodes": ds.num_episodes,
        "camera_keys": cam, "plain_image_type": type(first).__name__,
        "plain_image_size": list(getattr(first, "size", ())),
        "streamed": len(streamed), "stats_keys": stats}))
    with out.open("wb") as f:
        np.savez(f, allow_pickle=False, **arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main())
