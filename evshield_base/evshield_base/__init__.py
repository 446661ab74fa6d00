"""EV-Shield base layer: what every node imports.

Modules
-------
contract   topic names, types, QoS, units, channel order, pack/unpack (the one place that
           defines the topic contract)
rosnode    rclpy helpers of the node packages: parameters, publishers and subscriptions of
           contract topics, writer-side match counts, executors, ``main()`` wrapper
"""

__version__ = "0.1.0"
