"""Entity paths and timelines of a replay: the one place that names them.

Every episode gets its own subtree ``/episodes/<stream>/<id>/``; below it the parts are fixed
names (relative paths below). Tests, the blueprint and the act loop's readers rely on them.
This module does not import rerun at import time (the ``vpa`` command imports it on start).
"""

from __future__ import annotations

from typing import Final

APPLICATION_ID: Final = "vpa"
DEFAULT_MAX_TABS: Final = 16  # tasks / episodes with a tab of their own in the layout
OVERVIEW_MAX: Final = 12  # a dataset's overview tab shows the first 12 episodes side by side
METHOD_COLUMNS: Final = 5  # methods per row of a task's view (more wrap to another row)
# Every image view the layout opens on spans at least this share of the window's width and of
# its height (5 methods and the goal in a row: 1/6; checked by the tests).
MIN_IMAGE_SHARE: Final = 0.12

# --- timelines --------------------------------------------------------------------------------
TIMELINE_STEP: Final = "step"  # the episode's own step: executions and episodes align on it
TIMELINE_LOG_TIME: Final = "log_time"  # wall clock of the recording (MCAP log time)
TIMELINES: Final = (TIMELINE_STEP, TIMELINE_LOG_TIME)

# --- entity paths -----------------------------------------------------------------------------
ROOT: Final = "/episodes"

OBS_IMAGE: Final = "observation/image"  # EncodedImage: the observed frames
OBS_ACTION: Final = "observation/action"  # Arrows2D in image pixels: the action at that frame
CONTEXT_IMAGE: Final = "context/image"  # EncodedImage: obstacles alone
GOAL_IMAGE: Final = "goal/image"  # EncodedImage (executions)
PLAN_IMAGE: Final = "plan/image"  # EncodedImage: the waypoint tracked at that step (executions)
PLAN_STRIP: Final = "plan/strip"  # EncodedImage: every waypoint of the plan in force, in a row
PLAN_STRIP_TRACKED: Final = "plan/strip/tracked"  # Boxes2D: the tracked one, boxed on the strip
TRACKER_IMAGE: Final = "tracker/image"  # EncodedImage: what the tracker saw (executions)
PLAN_TRACK: Final = "plan/track"  # Scalars plan/track/{plan,waypoint}: what is being tracked
PLAN_WAYPOINT: Final = "plan/track/waypoint"  # Scalars: index of the tracked waypoint
PLAN_ID: Final = "plan/track/plan"  # Scalars: id of the plan in force
PLAN_SCORES: Final = "plan/scores"  # TextDocument: the candidates' scores, chosen one marked
DISTANCE: Final = "distance"  # Scalars: distance to goal (``distance`` events)
STATUS: Final = "status"  # TextDocument per step: step, waypoint, distance; then the outcome
OUTCOME: Final = "outcome"  # TextLog at the last step: success or not, final distance, reason
FINAL_DISTANCE: Final = "outcome/final_distance"  # Scalars: the final distance, at the last step
STATE: Final = "state"  # Scalars state/<name>: one series per state column
ACTION: Final = "action"  # Scalars action/<name>: one series per action column
EVENTS: Final = "events"  # TextLog
INFO: Final = "info"  # TextDocument (static): facts, status, warnings


def episode_root(stream: str, episode_id: str) -> str:
    """The entity subtree of one episode: ``/episodes/<stream>/<id>``."""
    import rerun as rr

    return f"{ROOT}/{stream}/{rr.escape_entity_path_part(episode_id)}"


def entity(root: str, part: str, name: str | None = None) -> str:
    """``root/part`` or ``root/part/<name>`` with ``name`` escaped (state and score names)."""
    if name is None:
        return f"{root}/{part}"
    import rerun as rr

    return f"{root}/{part}/{rr.escape_entity_path_part(name)}"
