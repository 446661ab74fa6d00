"""EV-Shield tooling around the ROS 2 nodes (the top layer: it imports the nodes' cores).

The topic contract and the node helpers are in :mod:`evshield_base` (the layer below the nodes).

Modules
-------
cli            the ``evshield`` command (sub-commands in ``cmd_<name>``: run, replay, bag, ...)
scenario       scenario YAML schema, validation, per-node parameter files
launcher       node processes: start, logs, failure detection, ordered shutdown, shm cleanup
session        one run: scenario -> parameter files -> processes -> bag -> metrics, PNG
noderun        ``python -m evshield.noderun <pkg>.node --ros-args ...`` (how nodes are started)
rungraph       the launcher's ROS side: discovery wait, start/stop, progress
recorder       ``evshield_recorder`` node: raw subscriptions into a crash-safe bag
recorder_core  the bag writer (rosbag2 layout, MCAP, ros2msg schemas) and recovery
msgdefs        ROS 2 message definitions from the installed .msg files
replay         republish a bag on its timeline; re-evaluate a controller on its frames
metrics        max/mean |Δf|, reduction, EV energy and peak power
plots          paper-style generator-frequency PNGs
"""

__version__ = "0.1.0"
