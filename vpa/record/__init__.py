"""Recording: recorder specs, policies (random poke, human), episodes, worker processes.

    from vpa.record import load_spec, record
    summary = record(load_spec("recorders/block-wall-random-poke.toml"), "datasets/block-wall")
"""

from vpa.record.episode import EpisodeResult, episode_id, episode_seeds, record_episode
from vpa.record.policies import POLICIES, make_policy
from vpa.record.recorder import record
from vpa.record.spec import RecorderSpec, check_env, load_spec, parse_spec
from vpa.record.summary import RecordSummary

__all__ = ["POLICIES", "EpisodeResult", "RecordSummary", "RecorderSpec", "check_env",
           "episode_id", "episode_seeds", "load_spec", "make_policy", "parse_spec", "record",
           "record_episode"]
