"""Episodes: schema, writer, reader, recovery, dataset folders."""

from vpa.log.metadata import EpisodeFacts
from vpa.log.reader import EpisodeReader, Event, RawMessage
from vpa.log.writer import EpisodeWriter

__all__ = ["EpisodeFacts", "EpisodeReader", "EpisodeWriter", "Event", "RawMessage"]
