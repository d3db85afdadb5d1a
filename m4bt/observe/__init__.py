"""Watching a mission: the logs that Groot2 and Foxglove open, the live monitors, replay.

- :mod:`~m4bt.observe.btxml`: the tree as BehaviorTree.CPP XML, with ``_uid`` and ``_fullpath``;
- :mod:`~m4bt.observe.btlog`: ``tree.btlog``, BT.CPP's FileLogger2 format (writer and reader);
- :mod:`~m4bt.observe.mcap_log`: ``run.mcap`` with ROS 2 message encodings (no rclpy);
- :mod:`~m4bt.observe.groot2`: the Groot2 live monitor (ZMQ, protocol 2);
- :mod:`~m4bt.observe.live`: the Foxglove WebSocket live view;
- :mod:`~m4bt.observe.replay`: ``m4bt replay RUN_FOLDER``.

Each of them is a :class:`~m4bt.observe.observer.RunObserver` that the executive calls after
every tick; none of them blocks a tick.
"""
