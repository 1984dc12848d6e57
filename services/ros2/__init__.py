"""The ROS 2 face of a run (docs/ros2.md).

- ``types.py``: the ROS 2 message layer: one rosbags typestore (Jazzy, with MAPIRlab's
  ``olfaction_msgs`` registered from the ``.msg`` files under ``msg/``), DDS type names, RIHS01
  type hashes, CDR through rosbags' serializer, and builders for the messages we publish.
- ``rmw_zenoh.py``: how rmw_zenoh (Jazzy/Kilted) lays ROS 2 out on Zenoh: topic key
  expressions, liveliness tokens with the QoS encoding, entity GIDs (pure; the attachment's
  Zenoh serialisation is in ``services/runtime/zext.py``).
- ``topics.py``: the topics of a run (names, types, QoS) and how our messages become them.
- ``gateway.py`` / ``__main__.py``: the gateway service, publishing while something subscribes.
- ``dds.py``: the same topics over DDS (Cyclone DDS), opt-in.
- ``rosbag_export.py``: ``cpt export RUN --rosbag DIR``.
- ``fleet.py``: an emulated ROS 2 fleet (the world simulator behind a real fleet's topics).
- ``lab.py`` / ``lab_bridge.py``: the lab TOML, the observation rule, and the service that
  stands in for the world simulator when the robots are real.
"""
