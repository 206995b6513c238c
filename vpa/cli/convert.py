"""``vpa convert rosbag|video``: import ROS bags or videos as episodes of a dataset folder.

    vpa convert rosbag pokes.bag --spec recorders/rope-pr2.toml --out datasets/rope
    vpa convert rosbag run1/ --image-topic /camera/image_raw --action-topic /poke --out DIR
    vpa convert rosbag arm.bag --action-topic /joint_states --action-fields position --out DIR
    vpa convert rosbag recordings/ --list-topics                   # image / action topics
    vpa convert video by_hand.mp4 --spec recorders/rope-video.toml --out datasets/rope
    vpa convert video 0 --domain rope --out datasets/rope           # camera 0, Ctrl-C ends
    vpa convert lerobot exports/pusht --image-key observation.image --out datasets/pusht

Flags override the spec. Converting again skips the episodes already there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from vpa.errors import ConvertError
from vpa.ingest.convert import ConvertReport
from vpa.ingest.convert_spec import ConvertSpec
from vpa.log.inspect import format_sync
from vpa.log.remote import is_uri
from vpa.parallel import add_ray_argument

NAME = "convert"
HELP = ("Import ROS1/ROS2 bags, videos (file or camera) or LeRobot v3 datasets as episodes of "
        "a dataset folder.")


def _common(p: argparse.ArgumentParser, out_required: bool = True) -> None:
    p.add_argument("--spec", type=Path, help="conversion spec (TOML); see vpa.ingest.convert_spec")
    p.add_argument("--out", required=out_required,
                   help="dataset folder (created if missing); rosbag: also a URI "
                        "(s3://bucket/prefix)")
    p.add_argument("--domain", help="domain of the episodes (overrides the spec)")
    p.add_argument("--name", help="spec name recorded in the episodes (overrides the spec)")
    p.add_argument("--max-frames", type=int, help="frames per episode ([episodes] max_frames)")
    p.add_argument("--gap-s", type=float, help="a time gap (s) that starts a new episode")
    p.add_argument("--stride", type=int, help="keep every n-th frame")
    p.add_argument("--min-frames", type=int,
                   help="shorter episodes are skipped ([episodes] min_frames, default 2)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="kind", metavar="KIND", required=True)
    rb = sub.add_parser("rosbag", help="ROS1 .bag files, ROS2 bag folders, .db3/.mcap files",
                        description="Convert ROS 1 / ROS 2 bags (read with rosbags' AnyReader) "
                                    "and Foxglove MCAP files (protobuf, JSON). A folder that is "
                                    "not a bag stands for the bags in it.")
    rb.add_argument("bags", nargs="+", type=Path, help="bags to convert, one after the other")
    rb.add_argument("--image-topic", help="camera topic (Image, CompressedImage, Foxglove "
                                          "images; default: the bag's only image topic)")
    rb.add_argument("--action-topic", help="action topic (labelled episodes)")
    rb.add_argument("--state-topic", help="numeric state topic")
    rb.add_argument("--reset-topic", help="a message here starts a new episode")
    rb.add_argument("--action-fields",
                    help="comma-separated field paths of the action to keep "
                         "(position, twist.linear, data[0], ...)")
    rb.add_argument("--action-mode", choices=("auto", "value", "delta"),
                    help="value: the message's numbers; delta: their change from frame to "
                         "frame; auto (default): delta for Pose/PoseStamped")
    rb.add_argument("--max-age-s", type=float, help="largest action age at its frame (s)")
    rb.add_argument("--workers", type=int,
                    help="threads decoding/preprocessing images while the bag is read "
                         "(default: one per core, at most 4; 0: none)")
    add_ray_argument(rb)
    rb.add_argument("--list-topics", action="store_true",
                    help="print each bag's topics, types, counts and what they can serve as "
                         "(image / action / numbers); convert nothing")
    _common(rb, out_required=False)
    vd = sub.add_parser("video", help="a video file or a camera index",
                        description="Convert a video file or camera into observation "
                                    "episodes (cv2.VideoCapture).")
    vd.add_argument("source", help="video file, or camera index (0, 1, ...)")
    vd.add_argument("--fps", type=float, help="frame rate when the source has no timestamps")
    vd.add_argument("--total-frames", type=int, help="stop after this many frames")
    _common(vd)
    _add_lerobot(sub)


def resolve_spec(args: argparse.Namespace) -> ConvertSpec:
    """The spec file (or the defaults) with the command's flags applied."""
    spec = ConvertSpec.from_file(args.spec) if args.spec else ConvertSpec()
    top = {k: v for k, v in (("domain", args.domain), ("name", args.name)) if v}
    episodes: dict[str, Any] = {
        k: v for k, v in (("max_frames", args.max_frames), ("gap_s", args.gap_s),
                          ("stride", args.stride), ("min_frames", args.min_frames))
        if v is not None}
    topics: dict[str, Any] = {}
    sync: dict[str, Any] = {}
    video: dict[str, Any] = {}
    if args.kind == "rosbag":
        topics = {k: v for k, v in (("image", args.image_topic), ("action", args.action_topic),
                                    ("state", args.state_topic),
                                    ("action_mode", args.action_mode)) if v}
        if args.action_fields:
            topics["action_fields"] = tuple(f.strip() for f in args.action_fields.split(",")
                                            if f.strip())
        if args.reset_topic:
            episodes["reset_topic"] = args.reset_topic
        if args.max_age_s is not None:
            sync["max_age_s"] = args.max_age_s
    else:
        video = {k: v for k, v in (("fps", args.fps), ("max_frames", args.total_frames))
                 if v is not None}
    return dataclasses.replace(
        spec, **top,
        topics=dataclasses.replace(spec.topics, **topics),
        sync=dataclasses.replace(spec.sync, **sync),
        episodes=dataclasses.replace(spec.episodes, **episodes),
        video=dataclasses.replace(spec.video, **video))


def _summary(report: ConvertReport) -> str:
    lines = [f"  {e.episode_id}  {e.frames:6d} frames  {e.status}"
             + (f"  sync: {format_sync(e.sync)}" if "matched" in e.sync else "")
             for e in report.episodes[:50]]
    if len(report.episodes) > 50:
        lines.append(f"  ... and {len(report.episodes) - 50} more")
    lines.append(f"{report.written} episode(s) written, {report.existing} already there, "
                 f"{report.too_short} too short (fewer than {report.min_frames} frames); "
                 f"{report.frames} frames from "
                 f"{report.messages} messages into {report.out}"
                 + (" (stopped by Ctrl-C)" if report.interrupted else ""))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Exit 0 when the conversion completed."""
    if args.kind == "lerobot":
        return _run_lerobot(args)
    if args.kind == "rosbag" and args.list_topics:
        from vpa.ingest.rosbag import expand_bags, list_topics

        listing = {str(b): list_topics(b) for b in expand_bags(args.bags)}
        if args.json:
            print(json.dumps({b: [dataclasses.asdict(t) for t in ts]
                              for b, ts in listing.items()}, indent=2))
        else:
            for bag, topics in listing.items():
                print(bag)
                for t in topics:
                    role = f"  {t.role}" if t.role else ""
                    detail = f" ({t.detail})" if t.detail else ""
                    print(f"  {t.topic}  {t.msgtype}  {t.count}{role}{detail}")
            print("roles: image = can be --image-topic; action = a command type "
                  "(--action-topic); numbers = usable as --action-topic/--state-topic with "
                  "--action-fields")
        return 0
    if args.out is None:
        raise ConvertError("--out DIR is required (the dataset folder to write)")
    spec = resolve_spec(args)
    if args.kind == "rosbag" and (args.ray is not None or is_uri(args.out)):
        return _convert_on_backend(args, spec)
    if is_uri(args.out):
        raise ConvertError(f"--out {args.out}: a video converts into a local folder; convert "
                           "there, then record or copy the episodes into the bucket")
    unit = "msg" if args.kind == "rosbag" else "frame"
    with tqdm(unit=unit, disable=None, file=sys.stderr, leave=False) as bar:
        if args.kind == "rosbag":
            from vpa.ingest.rosbag import convert_rosbag, default_workers

            workers = default_workers() if args.workers is None else args.workers
            report = convert_rosbag(args.bags, spec, args.out, progress=bar.update,
                                    workers=workers)
        else:
            from vpa.ingest.video import convert_video, parse_source

            report = convert_video(parse_source(args.source), spec, args.out,
                                   progress=bar.update)
    print(json.dumps(report.to_dict(), indent=2) if args.json else _summary(report))
    return 0


def _add_lerobot(sub: Any) -> None:
    lr = sub.add_parser("lerobot", help="a local LeRobot v3 dataset (parquet images or mp4 "
                        "videos)", description="Convert a local LeRobot v3 dataset: one "
                        "episode per LeRobot episode, a camera as the observation image, "
                        "`action` as the labelled stream.")
    lr.add_argument("root", type=Path, help="the LeRobot dataset folder (meta/info.json)")
    lr.add_argument("--out", type=Path, required=True, help="dataset folder (created if "
                    "missing)")
    lr.add_argument("--spec", type=Path, help="conversion spec (TOML): domain, name, "
                    "[preprocess], [episodes] min_frames")
    lr.add_argument("--domain", help="domain of the episodes (overrides the spec)")
    lr.add_argument("--name", help="spec name recorded in the episodes (overrides the spec)")
    lr.add_argument("--image-key", help="camera feature to use (default: the only one)")
    lr.add_argument("--action-key", default="action", help="action feature (default action)")
    lr.add_argument("--no-actions", action="store_true",
                    help="import observation episodes, ignoring the actions")
    lr.add_argument("--context-key", help="camera whose first frame is each episode's context "
                    "image (e.g. observation.images.context of a vpa export)")
    lr.add_argument("--json", action="store_true", help="print the report as JSON")


def _run_lerobot(args: argparse.Namespace) -> int:
    from vpa.ingest.lerobot import convert_lerobot

    spec = ConvertSpec.from_file(args.spec) if args.spec else ConvertSpec()
    spec = dataclasses.replace(spec, **{k: v for k, v in (("domain", args.domain),
                                                          ("name", args.name)) if v})
    with tqdm(unit="frame", disable=None, file=sys.stderr, leave=False) as bar:
        report = convert_lerobot(args.root, spec, args.out, image_key=args.image_key,
                                 action_key=None if args.no_actions else args.action_key,
                                 context_key=args.context_key, progress=bar.update)
    print(json.dumps(report.to_dict(), indent=2) if args.json else _summary(report))
    return 0


def _convert_on_backend(args: argparse.Namespace, spec: ConvertSpec) -> int:
    """One task per bag (on Ray with --ray, else here); the bar counts bags."""
    from vpa.ingest.distributed import convert_rosbags_on
    from vpa.ingest.rosbag import default_workers
    from vpa.parallel import make_backend, progress_bar

    threads = default_workers() if args.workers is None else args.workers
    with make_backend(ray=args.ray) as backend, \
            progress_bar(len(args.bags), "convert", "bag", None) as bar:
        report = convert_rosbags_on(backend, args.bags, spec, args.out, workers=threads,
                                    on_bag=lambda r: bar.update(1))
        where = backend.describe()
    print(json.dumps({**report.to_dict(), "cluster": where}, indent=2) if args.json
          else f"{_summary(report)}\non {where}")
    return 0
