"""Recording, reading, replaying and analysing runs as rosbag2-compatible MCAP bags.

* :mod:`.schema` -- message definitions (``ros2msg`` schema text) and RIHS01 type hashes, from
  ``rosbags``' type store (ROS-free);
* :mod:`.writer` -- :class:`BagWriter`: raw CDR bytes into a chunked MCAP file laid out the way
  rosbag2's MCAP storage plugin lays it out, plus ``metadata.yaml`` (ROS-free);
* :mod:`.reader` -- :class:`BagReader`: complete and truncated bags, truncation reported (ROS-free);
* :mod:`.reindex` -- ``delta bag reindex``: a cut-off bag made whole (summary, indexes, metadata.yaml; ROS-free);
* :mod:`.analyze` -- a bag to the arrays and metrics of :mod:`delta_control.metrics` (ROS-free);
* :mod:`.recorder_node`, :mod:`.replay` -- the rclpy nodes behind ``delta record`` and ``delta replay``.

Layout and behaviour are documented in ``docs/recording.md``.
"""
