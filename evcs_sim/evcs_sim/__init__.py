"""Simulated EV charging stations: OCPP 2.1 clients of the CMS bridge over a real WebSocket (no ROS)."""

__version__ = "0.1.0"
