"""Every key string of the episode format: topics, metadata keys, file names, streams.

One module owns them so that writer, reader, converters and replay cannot drift apart.
"""

from __future__ import annotations

from typing import Final

# --- topics ---------------------------------------------------------------------------------
TOPIC_IMAGE: Final = "/observation/image"
TOPIC_CONTEXT: Final = "/observation/context"
TOPIC_ACTION: Final = "/action"
TOPIC_STATE: Final = "/state"
TOPIC_EVENT: Final = "/event"
TOPIC_GOAL_IMAGE: Final = "/goal/image"
TOPIC_PLAN_IMAGE: Final = "/plan/image"
TOPIC_PLAN_LATENT: Final = "/plan/latent"
TOPIC_PLAN_SCORE: Final = "/plan/score"

TOPIC_TRACKER_IMAGE: Final = "/tracker/image"  # what the tracker saw (reconstruct_observation)
IMAGE_TOPICS: Final = (TOPIC_IMAGE, TOPIC_CONTEXT, TOPIC_GOAL_IMAGE, TOPIC_PLAN_IMAGE,
                       TOPIC_TRACKER_IMAGE)

# --- streams --------------------------------------------------------------------------------
STREAM_LABELLED: Final = "labelled"
STREAM_OBSERVATION: Final = "observation"
STREAM_EXECUTION: Final = "execution"
STREAMS: Final = (STREAM_LABELLED, STREAM_OBSERVATION, STREAM_EXECUTION)

# --- episode status -------------------------------------------------------------------------
STATUS_COMPLETE: Final = "complete"
STATUS_RECOVERED: Final = "recovered"
STATUS_INCOMPLETE: Final = "incomplete"  # no status record: a file cut short and not recovered
STATUSES: Final = (STATUS_COMPLETE, STATUS_RECOVERED)

# --- MCAP records ---------------------------------------------------------------------------
MCAP_PROFILE: Final = "ros2"
MESSAGE_ENCODING: Final = "cdr"
SCHEMA_ENCODING: Final = "ros2msg"
META_EPISODE: Final = "vpa.episode"  # facts known when recording starts
META_STATUS: Final = "vpa.status"  # written by finish()/recover: status, steps
ATTACHMENT_SPEC: Final = "recorder_spec.toml"
ATTACHMENT_SPEC_MEDIA: Final = "application/toml"
IMAGE_FRAME_ID: Final = "camera"

# --- files ----------------------------------------------------------------------------------
EPISODE_SUFFIX: Final = ".mcap"
PARTIAL_SUFFIX: Final = ".mcap.partial"
INDEX_DIR: Final = "index"

# --- limits of the episode format ---------------------------------------------------------
MAX_STEP: Final = 2**31 - 1  # the index stores steps as int32; the writer and readers refuse more
MAX_IMAGE_SIDE_PX: Final = 4096  # larger images are a mistake (a wrong shape), not data
IMAGE_CHANNELS: Final = (1, 3)  # grey or RGB: what the PNG decoder hands back
