"""Foxglove / ROS 2 views of a run: ``run.mcap`` (``--mcap``), ROS 2 message types encoded
in CDR (the ``mcap`` extra: ``mcap``, ``rosbags``)."""

from .mcap_file import read_mcap, write_mcap
from .team import team_messages, topics

__all__ = ["read_mcap", "team_messages", "topics", "write_mcap"]
